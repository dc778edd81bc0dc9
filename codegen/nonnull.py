"""Drop CasADi's per-element null-pointer tests from units whose caller passes every buffer.

CasADi's generated functions accept a null ``arg[i]`` (read as zeros) and a null ``res[i]``
(output not wanted), and test the pointer at every element: ``a3=arg[7]? arg[7][0] : 0;`` and
``if (res[1]!=0) res[1][4]=a45;``. The C API (:mod:`codegen.capi`) always passes every input
and output, so for its units these tests are dead code that costs a compare and a branch per
element on a microcontroller (about 70 of the full two-link law's instructions per step).
:func:`drop_null_tests` removes exactly these two forms; the unit's banner then states the
contract (every ``arg[i]`` and ``res[i]`` non-null).
"""

from __future__ import annotations

import re

_ARG_READ = re.compile(r"\barg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0\b")
_RES_WRITE = re.compile(r"\bif \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)")
_ANY_TEST = re.compile(r"\barg\[\d+\]\s*\?|\bif \(res\[\d+\]\s*!=\s*0\) res\[\d+\]\[")


def drop_null_tests(c_text: str) -> tuple[str, int]:
    """``c_text`` without the per-element pointer tests, and how many were removed.

    Raises if a per-element test of another form is left (CasADi changed its output): the
    caller would otherwise silently keep paying for it or, worse, half the unit would test.
    """
    text, reads = _ARG_READ.subn(r"arg[\1][\2]", c_text)
    text, writes = _RES_WRITE.subn(r"\2", text)
    left = _ANY_TEST.search(text)
    if left:
        line = text[text.rfind("\n", 0, left.start()) + 1 : text.find("\n", left.start())]
        raise ValueError(f"a per-element null-pointer test of an unknown form is left: {line.strip()!r}")
    return text, reads + writes
