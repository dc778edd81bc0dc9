"""Self-contained single-precision sine and cosine for emitted float units.

A float unit that called ``sinf``/``cosf`` computed different last bits with every maths
library (newlib on a Cortex-M, glibc on the host), needed newlib's 600-byte Payne–Hanek stack
frame for huge arguments and reduced the same angle once per call. :func:`self_contained_trig`
rewrites the unit so that it carries its own ``rled_sincosf`` (float arithmetic and one
float/int conversion only, so every IEEE-754 single-precision machine with round-to-nearest
computes the same bits) and evaluates it once per distinct angle: CasADi's
``aN=sinf(aM);`` and ``aK=cosf(aM);`` of the same value of ``aM`` share one call.

Accuracy (tests/test_trig.py, against double-precision ``sin``/``cos`` of the float argument):

* ``|x| <= 102943`` (2^16 π/2): absolute error at most :data:`ABS_ERROR_BOUND` = 2^-23 (one
  unit in the last place of 1.0; 0.82 of it measured on 5.9 million arguments, within 4 ulp of
  the result for |x| <= 1e4 and 1 ulp of the sine for |x| < 0.5); the argument is reduced by
  Cody–Waite with π/2 in four float parts, the first three with 8 significant bits, so
  ``k·P1``, ``k·P2``, ``k·P3`` are exact for ``|k| <= 2^16`` and π/2 is carried to ~2^-55;
* beyond, finite ``x``: first folded by 2π in float arithmetic (at most 6 folds from FLT_MAX),
  which moves the angle by a few ulp(x) (ulp(1e5) ≈ 0.008 rad): finite, in [-1, 1], and the
  sine of an angle within the float's own resolution of x;
* NaN or infinite ``x``: NaN, like ``sinf``.

Constant stack (a few scalars), no loop beyond the bounded fold, no table.
"""

from __future__ import annotations

import re

ABS_ERROR_BOUND = 2.0**-23
"""Stated absolute error of ``rled_sincosf`` for |x| <= 2^16 π/2 (checked densely by the tests)."""

EXACT_MAX = 102943.0
"""Largest |x| reduced without the 2π fold (2^16 π/2, rounded down)."""

SINCOS_C = """\
/* rled_sincosf: sine and cosine of x in float arithmetic only (rled codegen.trig), so this unit
 * computes the same bits on every IEEE single-precision machine (Cortex-M4F, x86-64 SSE) and needs
 * no libm sinf/cosf. |x| <= 102943 (2^16 pi/2): absolute error <= 2^-23; beyond: folded by
 * 2 pi first (the angle moves by a few ulp(x)); NaN or infinite x: NaN. */
static void rled_sincosf(float x, float* s_out, float* c_out) {
  float k, r, z, s, c;
  unsigned q;
  int i;
  if (x - x != 0.0f) { /* NaN or infinite */
    *s_out = x - x;
    *c_out = x - x;
    return;
  }
  for (i = 0; i < 8 && !(x <= 102943.0f && x >= -102943.0f); ++i) {
    k = x * 1.59154937e-1f; /* 1/(2 pi) */
    if (k < 8388608.0f && k > -8388608.0f) k = (float)(int)k; /* else k is an integer already */
    x = x - k * 6.28318548f;
  }
  if (!(x <= 102943.0f && x >= -102943.0f)) x = 0.0f; /* unreachable: 6 folds suffice */
  k = x * 6.36619747e-1f; /* 2/pi; |k| <= 65536 */
  i = (int)(k < 0.0f ? k - 0.5f : k + 0.5f);
  k = (float)i;
  /* Cody-Waite: pi/2 = P1 + P2 + P3 + P4, P1..P3 with 8 significant bits (k*Pj exact). */
  r = x - k * 1.5703125f;
  r = r - k * 4.825592041015625e-4f;
  r = r - k * 1.2665987014770508e-6f;
  r = r - k * 9.920936294705e-10f;
  z = r * r;
  /* Minimax polynomials on [-pi/4, pi/4] (Cephes sinf/cosf coefficients). */
  s = ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r + r;
  c = ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z
      - 0.5f * z + 1.0f;
  q = (unsigned)i & 3u; /* the quadrant, k mod 4 (also for negative k) */
  if (q == 0u) {
    *s_out = s;
    *c_out = c;
  } else if (q == 1u) {
    *s_out = c;
    *c_out = -s;
  } else if (q == 2u) {
    *s_out = -s;
    *c_out = -c;
  } else {
    *s_out = -c;
    *c_out = s;
  }
}
"""

_WRAPPERS_C = {
    "sinf": "static float rled_sinf(float x) { float s, c; rled_sincosf(x, &s, &c); return s; }\n",
    "cosf": "static float rled_cosf(float x) { float s, c; rled_sincosf(x, &s, &c); return c; }\n",
}

_VAR = r"(?:a\d+)"  # CasADi's scalar locals: assigned only by "aN=...;" (never through a pointer)
_ASSIGN = re.compile(rf"^\s*({_VAR})=(?!=)")
_TRIG_STMT = re.compile(rf"^(\s*)({_VAR})=(sinf|cosf)\(({_VAR})\);\s*$")
_TRIG_CALL = re.compile(r"(?<![\w.])(sinf|cosf)(\s*\()")
_FUNCTION_START = re.compile(r"^(static )?\w[\w\s\*]*\([^;]*\)\s*\{\s*$")


def self_contained_trig(c_text: str) -> str:
    """``c_text`` (a float unit) with its ``sinf``/``cosf`` calls replaced by ``rled_sincosf``.

    Statements ``aN=sinf(aM);``/``aN=cosf(aM);`` that read the same assignment of ``aM`` within
    one function (CasADi's bodies are straight-line) share one ``rled_sincosf`` call; any
    other call goes through a one-result wrapper. Returns the text unchanged when it has no
    such call. Raises if a call is left over (a form this pass does not know).
    """
    if not _TRIG_CALL.search(c_text):
        return c_text
    lines = c_text.split("\n")
    version: dict[str, int] = {}
    shared: dict[tuple[str, int], int] = {}
    out: list[str] = []
    for line in lines:
        if _FUNCTION_START.match(line) or line.startswith("}"):
            version, shared = {}, {}  # a new function body: nothing shared across functions
        m = _TRIG_STMT.match(line)
        if m:
            indent, target, fn, angle = m.groups()
            key = (angle, version.get(angle, 0))
            which = "s" if fn == "sinf" else "c"
            if key not in shared:
                shared[key] = k = len(shared)
                out.append(f"{indent}float rled_s{k}, rled_c{k};")
                out.append(f"{indent}rled_sincosf({angle}, &rled_s{k}, &rled_c{k});")
            out.append(f"{indent}{target}=rled_{which}{shared[key]};")
        else:
            out.append(line)
        assigned = _ASSIGN.match(line)
        if assigned:
            version[assigned.group(1)] = version.get(assigned.group(1), 0) + 1
    text = "\n".join(out)
    left = sorted({m.group(1) for m in _TRIG_CALL.finditer(text)})
    helpers = SINCOS_C + "".join(_WRAPPERS_C[name] for name in left)
    text = _TRIG_CALL.sub(lambda m: "rled_" + m.group(1) + m.group(2), text)
    include = "#include <math.h>\n"
    if include not in text:
        raise ValueError("the float unit has no '#include <math.h>' to place rled_sincosf after")
    return text.replace(include, include + "\n" + helpers, 1)
