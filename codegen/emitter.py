"""Emit a set of CasADi functions as one embedded-grade C unit (a ``.c`` and a ``.h``).

Declare, then generate: :func:`emit` takes the functions of one unit, renames them to the
stable symbols ``<prefix>_<quantity>``, generates them in one ``casadi.CodeGenerator`` pass and
post-processes the text so that the unit

* compiles under ``-std=c99 -Wall -Wextra -Werror -pedantic`` (unused work-array parameters are
  cast to ``void``),
* with ``real="float"`` also under ``-Wdouble-promotion -Wfloat-conversion``: every floating
  literal gets an ``f`` suffix and every ``<math.h>`` call its float variant (``sin`` ->
  ``sinf``), so no computation silently happens in double,
* has an include guard and upper-case compile-time work-array sizes
  (``<PREFIX>_<QUANTITY>_SZ_ARG/RES/IW/W``), and no dynamic allocation,
* is byte-identical whenever it is regenerated from the same functions (no timestamps, no paths).
"""

from __future__ import annotations

import logging
import math
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .compiler import write_atomic
from .nonnull import drop_null_tests
from .trig import self_contained_trig

log = logging.getLogger(__name__)

REAL_TYPES: tuple[str, ...] = ("double", "float")
"""Values accepted for ``casadi_real``."""

FLT_MAX = 3.4028234663852886e38
FLT_MIN = 1.1754943508222875e-38  # smallest normal float

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)

# Per-function symbols CasADi exports next to the function itself (and we must not collide with).
_CASADI_SUFFIXES: tuple[str, ...] = (
    "_checkout",
    "_release",
    "_incref",
    "_decref",
    "_n_in",
    "_n_out",
    "_default_in",
    "_name_in",
    "_name_out",
    "_sparsity_in",
    "_sparsity_out",
    "_work",
    "_work_bytes",
    "_alloc_mem",
    "_init_mem",
    "_free_mem",
    "_jac",
)
# Unit-level symbols CasADi exports, named after the unit.
_UNIT_SUFFIXES: tuple[str, ...] = ("_casadi_version", "_casadi_int_size", "_casadi_real_size")

# C99 <math.h> double functions that have a float twin ``<name>f``.
MATH_FUNCTIONS: frozenset[str] = frozenset(
    "acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1 frexp "
    "ilogb ldexp log log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc "
    "lgamma tgamma ceil floor nearbyint rint lrint llrint round lround llround trunc fmod "
    "remainder remquo copysign nan nextafter fdim fmax fmin fma".split()
)

HEAP_FUNCTIONS: frozenset[str] = frozenset(
    {
        "malloc",
        "calloc",
        "realloc",
        "free",
        "aligned_alloc",
        "posix_memalign",
        "memalign",
        "valloc",
        "pvalloc",
        "reallocarray",
    }
)
"""Symbols whose use means dynamic allocation (forbidden in emitted units)."""

# A C token stream is split into code and non-code (comments, string and char literals).
_NON_CODE = re.compile(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.S)
_FLOAT_LITERAL = re.compile(r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_MATH_CALL = re.compile(r"(?<![\w.])(?<!->)(" + "|".join(sorted(MATH_FUNCTIONS)) + r")(\s*\()")
_SIZE_DEFINE = re.compile(r"^#define (\w+)_SZ_(ARG|RES|IW|W) (\d+)\s*$", re.M)


@dataclass(frozen=True)
class EmittedFunction:
    """One function of an emitted unit: its C symbol, its interface and its work-array sizes."""

    name: str
    """C symbol, ``<prefix>_<quantity>``."""
    quantity: str
    name_in: tuple[str, ...]
    name_out: tuple[str, ...]
    shape_in: tuple[tuple[int, int], ...]
    shape_out: tuple[tuple[int, int], ...]
    nnz_in: tuple[int, ...]
    nnz_out: tuple[int, ...]
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int

    @property
    def macro(self) -> str:
        """Upper-case stem of this function's ``#define`` names, e.g. ``TWOLINK_FULL_LAW``."""
        return self.name.upper()


@dataclass(frozen=True)
class EmittedUnit:
    """A generated C unit: where its files are and what they contain."""

    name: str
    """Unit name; the files are ``<name>.c`` and ``<name>.h``."""
    prefix: str
    real: str
    """``casadi_real`` of the unit: ``"double"`` or ``"float"``."""
    source: Path
    header: Path
    functions: tuple[EmittedFunction, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """C symbols of the unit's functions, in declaration order."""
        return tuple(f.name for f in self.functions)

    @property
    def out_dir(self) -> Path:
        """Directory holding the unit's files."""
        return self.source.parent

    def function(self, name: str) -> EmittedFunction:
        """The emitted function with C symbol or quantity ``name``."""
        for f in self.functions:
            if name in (f.name, f.quantity):
                return f
        raise KeyError(f"unit {self.name!r} has no function {name!r}; it has {list(self.names)}")


def check_identifier(value: object, what: str) -> str:
    """Return ``value`` if it is a valid, non-keyword C identifier, else raise naming it."""
    if not isinstance(value, str):
        raise TypeError(f"{what} must be a str, got {type(value).__name__} {value!r}")
    if not _IDENT.match(value) or value in _C_KEYWORDS:
        raise ValueError(
            f"{what}={value!r} is not a valid C identifier; use letters, digits and '_' only, "
            "not starting with a digit and not a C keyword"
        )
    return value


def check_real(real: object) -> str:
    """Return ``real`` if it is a supported ``casadi_real`` type, else raise naming it."""
    if real not in REAL_TYPES:
        raise ValueError(f"real={real!r} is not supported; use one of {list(REAL_TYPES)}")
    return str(real)


def emit(
    functions: Sequence[ca.Function] | Mapping[str, ca.Function],
    out_dir: Path | str,
    *,
    prefix: str,
    real: str = "double",
    unit: str | None = None,
    nonnull_io: bool = False,
) -> EmittedUnit:
    """Generate ``functions`` in one pass into ``<out_dir>/<unit>.c`` and ``<unit>.h``.

    ``functions`` is a sequence of functions named by quantity (``"D"``, ``"step"``; a name that
    already starts with ``"<prefix>_"`` is kept) or a mapping quantity -> function. Each is
    emitted as the C symbol ``<prefix>_<quantity>``. ``unit`` defaults to ``prefix``. Files are
    rewritten only when their bytes change. Returns the unit's description.

    A float unit computes sine and cosine with its own ``rled_sincosf`` (:mod:`codegen.trig`),
    once per distinct angle. ``nonnull_io=True`` (for callers that pass every ``arg[i]`` and
    ``res[i]``, like the C API) drops CasADi's per-element null-pointer tests
    (:mod:`codegen.nonnull`).
    """
    real = check_real(real)
    check_identifier(prefix, "prefix")
    unit_name = check_identifier(prefix if unit is None else unit, "unit")
    declared = _declare(functions, prefix)
    symbols = [symbol for symbol, _, _ in declared]
    _check_clashes(symbols, unit_name)
    renamed = [_rename(f, symbol) for symbol, _, f in declared]

    options: dict[str, bool | str] = {
        "with_header": True,
        "casadi_real": real,
        "with_mem": False,
        "with_export": True,
        "main": False,
        "mex": False,
        "verbose": True,
    }
    generator = ca.CodeGenerator(unit_name, options)
    for f in renamed:
        generator.add(f)
    with tempfile.TemporaryDirectory(prefix="rled-emit-") as tmp:
        generator.generate(str(Path(tmp)) + "/")
        c_text = (Path(tmp) / f"{unit_name}.c").read_text()
        h_text = (Path(tmp) / f"{unit_name}.h").read_text()

    _check_no_heap_text(c_text, unit_name, symbols)
    _check_internal_clashes(c_text, unit_name, symbols)
    sizes = _work_sizes(h_text, c_text, symbols)
    c_text = postprocess(c_text, real)
    h_text = postprocess(h_text, real)
    if real == "float":
        c_text = self_contained_trig(c_text)
    if nonnull_io:
        c_text, _ = drop_null_tests(c_text)
    entries = tuple(
        _describe(f, symbol, quantity, sizes[symbol])
        for (symbol, quantity, _), f in zip(declared, renamed, strict=False)
    )
    banner = _banner(unit_name, real, entries, nonnull_io)
    c_text = banner + c_text
    h_text = _finish_header(banner, h_text, unit_name, entries)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    source, header = out / f"{unit_name}.c", out / f"{unit_name}.h"
    write_if_changed(source, c_text)
    write_if_changed(header, h_text)
    log.info("emitted unit %s (%s): %s", unit_name, real, ", ".join(e.name for e in entries))
    return EmittedUnit(name=unit_name, prefix=prefix, real=real, source=source, header=header, functions=entries)


def write_if_changed(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` unless it already holds exactly these bytes; True if written."""
    data = text.encode()
    if path.is_file() and path.read_bytes() == data:
        return False
    write_atomic(path, data)
    return True


# --------------------------------------------------------------------------- declaration


def _declare(
    functions: Sequence[ca.Function] | Mapping[str, ca.Function], prefix: str
) -> list[tuple[str, str, ca.Function]]:
    """Validate the declared functions; return (symbol, quantity, function) triples."""
    if isinstance(functions, ca.Function):
        raise TypeError(
            f"functions must be a list or a mapping of casadi.Function, got the single function "
            f"{functions.name()!r}; wrap it in a list: emit([f], ...)"
        )
    if isinstance(functions, Mapping):
        items: list[tuple[str | None, ca.Function, str]] = [
            (str(k), v, f"functions[{k!r}]") for k, v in functions.items()
        ]
    elif isinstance(functions, (str, bytes)) or not isinstance(functions, Sequence):
        raise TypeError(f"functions must be a list or a mapping of casadi.Function, got {type(functions).__name__}")
    else:
        items = [(None, v, f"functions[{i}]") for i, v in enumerate(functions)]
    if not items:
        raise ValueError("functions is empty; declare at least one casadi.Function to emit")
    declared: list[tuple[str, str, ca.Function]] = []
    seen: dict[str, str] = {}
    for key, f, where in items:
        if not isinstance(f, ca.Function):
            raise TypeError(f"{where} is a {type(f).__name__}, not a casadi.Function")
        name = key if key is not None else f.name()
        quantity = name[len(prefix) + 1 :] if name.startswith(prefix + "_") else name
        check_identifier(quantity, f"quantity of {where} (function {f.name()!r})")
        symbol = f"{prefix}_{quantity}"
        if symbol in seen:
            raise ValueError(
                f"name clash: {where} and {seen[symbol]} would both be emitted as {symbol!r}; "
                "give each function a distinct quantity name"
            )
        if f.has_free():
            raise ValueError(
                f"{where} ({f.name()!r}) has free symbols {f.get_free()}; make them inputs before emitting"
            )
        seen[symbol] = where
        declared.append((symbol, quantity, f))
    return declared


def _check_clashes(symbols: list[str], unit: str) -> None:
    """Reject symbols that collide with CasADi's derived symbols or with each other's macros."""
    derived = {s + suffix: s for s in symbols for suffix in _CASADI_SUFFIXES}
    derived.update({unit + suffix: f"unit {unit!r}" for suffix in _UNIT_SUFFIXES})
    upper: dict[str, str] = {}
    for s in symbols:
        if s in derived:
            raise ValueError(
                f"name clash: function {s!r} collides with the symbol CasADi derives from "
                f"{derived[s]!r}; rename the quantity"
            )
        if s.upper() in upper:
            raise ValueError(
                f"name clash: {s!r} and {upper[s.upper()]!r} differ only in case, so their "
                f"{s.upper()}_SZ_* macros collide; rename one quantity"
            )
        upper[s.upper()] = s


def _check_internal_clashes(c_text: str, unit: str, symbols: list[str]) -> None:
    """Reject symbols equal to CasADi's internal ``<unit>_<id>`` names (``f0``, ``sq``, ...)."""
    internal = {f"{unit}_{ident}" for ident in re.findall(r"CASADI_PREFIX\((\w+)\)", c_text)}
    for s in symbols:
        if s in internal:
            raise ValueError(
                f"name clash: function {s!r} collides with an internal symbol CasADi names "
                f"after the unit {unit!r}; rename the quantity or pass another unit name"
            )


def _rename(f: ca.Function, symbol: str) -> ca.Function:
    """A copy of ``f`` named ``symbol`` (same inputs, outputs and their names).

    SX functions are re-evaluated symbolically and MX functions inlined, so the emitted code is
    flat; any other function (map, external, ...) is wrapped in an MX call.
    """
    if f.name() == symbol:
        return f
    if f.is_a("SXFunction"):
        sx_args = f.sx_in()
        return ca.Function(symbol, sx_args, f.call(sx_args), f.name_in(), f.name_out())
    args = f.mx_in()
    outs = f.call(args, f.is_a("MXFunction"), False)
    return ca.Function(symbol, args, outs, f.name_in(), f.name_out())


def _describe(f: ca.Function, symbol: str, quantity: str, sizes: dict[str, int]) -> EmittedFunction:
    """Record a function's interface and its generated work-array sizes."""
    sp_in = [f.sparsity_in(i) for i in range(f.n_in())]
    sp_out = [f.sparsity_out(i) for i in range(f.n_out())]
    return EmittedFunction(
        name=symbol,
        quantity=quantity,
        name_in=tuple(f.name_in()),
        name_out=tuple(f.name_out()),
        shape_in=tuple((s.size1(), s.size2()) for s in sp_in),
        shape_out=tuple((s.size1(), s.size2()) for s in sp_out),
        nnz_in=tuple(s.nnz() for s in sp_in),
        nnz_out=tuple(s.nnz() for s in sp_out),
        sz_arg=sizes["ARG"],
        sz_res=sizes["RES"],
        sz_iw=sizes["IW"],
        sz_w=sizes["W"],
    )


def _work_sizes(h_text: str, c_text: str, symbols: list[str]) -> dict[str, dict[str, int]]:
    """Work-array sizes of the generated code (not of CasADi's virtual machine, which differ)."""
    found: dict[str, dict[str, int]] = {s: {} for s in symbols}
    for name, kind, value in _SIZE_DEFINE.findall(h_text):
        if name in found:
            found[name][kind] = int(value)
    for s in symbols:
        if len(found[s]) < 4:  # older CasADi: read them from <name>_work() instead
            body = re.search(rf"int {s}_work\(.*?\{{(.*?)\n\}}", c_text, re.S)
            if body:
                for kind, value in re.findall(r"if \(sz_(arg|res|iw|w)\) \*sz_\w+ = (\d+);", body.group(1)):
                    found[s][kind.upper()] = int(value)
        if len(found[s]) < 4:
            raise RuntimeError(
                f"could not read the work-array sizes of {s!r} from the CasADi "
                f"{ca.__version__} output; this CasADi version is not supported by codegen.emit"  # type: ignore[attr-defined]  # casadi's stub omits __version__
            )
    return found


def _check_no_heap_text(c_text: str, unit: str, symbols: list[str]) -> None:
    """Refuse generated code that allocates memory (e.g. functions embedding solvers)."""
    code = mask_non_code(c_text)
    used = sorted({m.group(1) for m in re.finditer(r"\b(\w+)\s*\(", code)} & HEAP_FUNCTIONS)
    needs_mem = [s for s in symbols if re.search(rf"\b{s}_alloc_mem\b", code)]
    if used or needs_mem or "casadi/mem.h" in c_text:
        raise ValueError(
            f"unit {unit!r} would allocate memory (calls {used or 'none'}, functions needing "
            f"memory objects: {needs_mem or 'none'}); emit only allocation-free functions "
            "(expand or replace solvers/externals that need memory)"
        )


# --------------------------------------------------------------------------- post-processing


def mask_non_code(text: str) -> str:
    """``text`` with comments, string and char literals blanked (newlines kept), same length."""
    return _NON_CODE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


def _map_code(text: str, transform) -> str:
    """Apply ``transform`` to the code parts of ``text``, leaving comments and literals alone."""
    pieces: list[str] = []
    last = 0
    for m in _NON_CODE.finditer(text):
        pieces.append(transform(text[last : m.start()]))
        pieces.append(m.group(0))
        last = m.end()
    pieces.append(transform(text[last:]))
    return "".join(pieces)


def postprocess(text: str, real: str) -> str:
    """Deterministic clean-up of CasADi's C output; see the module docstring."""
    text = void_unused_parameters(text)
    if real == "float":
        text = _map_code(text, _to_float_code)
        code = mask_non_code(text)
        if re.search(r"\bdouble\b", code):
            line = next(ln for ln in code.splitlines() if re.search(r"\bdouble\b", ln))
            raise ValueError(
                f"CasADi generated code that hard-codes 'double' ({line.strip()!r}); this "
                "function cannot be emitted with real='float', emit it with real='double'"
            )
    return text


def _to_float_code(code: str) -> str:
    """Float literals get an ``f`` suffix; double math calls become their float variants."""

    def literal(m: re.Match[str]) -> str:
        token = m.group(1)
        value = float(token)
        if math.isfinite(value) and abs(value) > FLT_MAX:
            raise ValueError(
                f"constant {token} does not fit in a float (|x| > {FLT_MAX:.8e}); rescale the "
                "model or emit it with real='double'"
            )
        if value != 0.0 and abs(value) < FLT_MIN:
            log.warning("constant %s is subnormal or zero in float precision", token)
        return token + "f"

    code = _FLOAT_LITERAL.sub(literal, code)
    return _MATH_CALL.sub(lambda m: m.group(1) + "f" + m.group(2), code)


def void_unused_parameters(text: str) -> str:
    """Insert ``(void)p;`` for every unused parameter ``p`` of every function definition.

    CasADi always passes ``iw, w, mem`` even when a function needs no work array, which
    ``-Wextra -Werror`` rejects as unused parameters.
    """
    code = mask_non_code(text)
    insertions: list[tuple[int, str]] = []
    depth, opened = 0, -1
    for m in re.finditer(r"[{}]", code):
        pos = m.start()
        if m.group() == "{":
            if depth == 0:
                if re.search(r"\bextern\s*$", code[max(0, pos - 40) : pos]):
                    continue  # extern "C" { ... }: a linkage block, not a scope
                opened = pos
            depth += 1
        elif depth > 0:
            depth -= 1
            if depth == 0:
                params = _definition_params(code, opened)
                if params:
                    body = code[opened + 1 : pos]
                    unused = [p for p in params if not re.search(rf"\b{re.escape(p)}\b", body)]
                    if unused:
                        insertions.append((opened + 1, "".join(f"\n  (void){p};" for p in unused)))
    for pos, snippet in reversed(insertions):
        text = text[:pos] + snippet + text[pos:]
    return text


def _definition_params(code: str, brace: int) -> list[str] | None:
    """Parameter names of the function definition whose body opens at ``brace``, or None."""
    j = brace - 1
    while j >= 0 and code[j].isspace():
        j -= 1
    if j < 0 or code[j] != ")":
        return None
    depth, k = 0, j
    while k >= 0:
        if code[k] == ")":
            depth += 1
        elif code[k] == "(":
            depth -= 1
            if depth == 0:
                break
        k -= 1
    if k < 0 or not re.search(r"[A-Za-z_]\w*\s*$", code[max(0, k - 200) : k]):
        return None
    names: list[str] = []
    for param in _split_top_level(code[k + 1 : j]):
        param = param.strip()
        if param in ("", "void", "..."):
            continue
        fp = re.search(r"\(\s*\*\s*([A-Za-z_]\w*)\s*\)", param)
        m = fp or re.search(r"([A-Za-z_]\w*)\s*(?:\[[^\]]*\]\s*)*$", param)
        if m is None:
            return None
        names.append(m.group(1))
    return names


def _split_top_level(params: str) -> list[str]:
    """Split a parameter list on commas that are not nested in parentheses."""
    parts, depth, start = [], 0, 0
    for idx, ch in enumerate(params):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(params[start:idx])
            start = idx + 1
    parts.append(params[start:])
    return parts


def _banner(unit: str, real: str, entries: tuple[EmittedFunction, ...], nonnull_io: bool = False) -> str:
    """Leading comment of both files: what the unit is and how it was produced."""
    lines = [
        f"/* Unit {unit}: {', '.join(e.name for e in entries)}.",
        f" * casadi_real = {real}. Generated by rled codegen.emit from CasADi {ca.__version__};",  # type: ignore[attr-defined]  # casadi's stub omits __version__
        " * do not edit by hand, regenerate instead. No dynamic allocation: callers provide the",
        " * work arrays, sized by the *_SZ_* macros of the header.",
    ]
    if real == "float":
        lines.append(" * Float post-processing: literals suffixed 'f', <math.h> calls -> float, sin/cos by the")
        lines.append(" * unit's own rled_sincosf (no libm sinf/cosf: the same bits on every IEEE float machine).")
    if nonnull_io:
        lines.append(" * Every arg[i] and res[i] must be non-null (the C API passes all): no per-element tests.")
    return "\n".join(lines) + "\n */\n"


def _finish_header(banner: str, h_text: str, unit: str, entries: tuple[EmittedFunction, ...]) -> str:
    """Add an include guard and upper-case compile-time sizes to CasADi's header."""
    guard = f"{unit.upper()}_H_INCLUDED"
    sizes = ["", "/* Compile-time work-array sizes: allocate arg/res/iw/w statically. */"]
    for e in entries:
        for kind, value in (
            ("SZ_ARG", e.sz_arg),
            ("SZ_RES", e.sz_res),
            ("SZ_IW", e.sz_iw),
            ("SZ_W", e.sz_w),
            ("N_IN", len(e.name_in)),
            ("N_OUT", len(e.name_out)),
        ):
            sizes.append(f"#define {e.macro}_{kind} {value}")
    return (
        f"{banner}#ifndef {guard}\n#define {guard}\n\n{h_text.rstrip()}\n"
        + "\n".join(sizes)
        + f"\n\n#endif /* {guard} */\n"
    )
