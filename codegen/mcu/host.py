"""The host reference build of a firmware's portable C, for bit-for-bit comparison.

The same sources as the image (API, CasADi unit, ``rled_entry.c``) compiled by the host C
compiler with the same value-relevant flags (``-std=c99 -ffp-contract=off -fno-math-errno``,
no ``-ffast-math``), driven through the same mailbox. Basic IEEE operations then round
identically on both machines, and float units compute sine and cosine with their own
``rled_sincosf`` (:mod:`codegen.trig`), so the laws' float C needs no libm function whose
last bits differ between glibc and newlib. For a law that still calls one (``tanhf``,
``expf``, ...), ``libm=emulator`` routes every one-argument libm call to the image's own
libm, evaluated in the emulator: host and target then run the same C with the same maths.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np

from ..compiler import build_shared
from ..emitter import write_if_changed
from ..host_build import strict_flags
from .firmware import Firmware
from .mailbox import MAILBOX

ROUTED_LIBM = (
    "sinf",
    "cosf",
    "tanf",
    "expf",
    "logf",
    "tanhf",
    "sinhf",
    "coshf",
    "asinf",
    "acosf",
    "atanf",
    "expm1f",
    "log1pf",
    "sin",
    "cos",
    "tan",
    "exp",
    "log",
    "tanh",
)
"""One-argument libm functions a host reference can route to the image's libm."""

_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_int, ctypes.c_double)


def _called_libm(fw: Firmware) -> list[str]:
    text = fw.capi.unit.source.read_text()
    return [name for name in ROUTED_LIBM if re.search(rf"\b{name}\s*\(", text)]


class HostReference:
    """The firmware's portable C built for the host; same mailbox interface as the emulator."""

    def __init__(self, fw: Firmware, libm=None, cache_dir: Path | None = None) -> None:
        self.fw = fw
        self.n, self.nxc = fw.capi.n, fw.capi.nxc
        self._ctype = ctypes.c_float if fw.real == "float" else ctypes.c_double
        self._dtype = np.float32 if fw.real == "float" else np.float64
        routed = _called_libm(fw) if libm is not None else []
        self.routed = tuple(routed)
        sources = list(fw.portable_sources)
        if routed:
            # One translation unit: <math.h> first, then the law's libm names redirected, then the
            # sources themselves (their own #include <math.h> is then a no-op).
            shim = fw.out_dir / "build" / "rled_host_reference.c"
            shim.parent.mkdir(exist_ok=True)
            lines = [
                "/* Host reference only: the law's libm calls go to a callback (the image's libm). */",
                "#include <math.h>",
                "double (*rled_host_libm)(int, double) = 0;",
            ]
            for k, name in enumerate(routed):
                t = "float" if name.endswith("f") else "double"
                lines.append(f"static {t} rled_ref_{name}({t} x) {{ return ({t})rled_host_libm({k}, (double)x); }}")
                lines.append(f"#define {name} rled_ref_{name}")
            lines += [f'#include "{p.name}"' for p in sources]
            write_if_changed(shim, "\n".join(lines) + "\n")
            sources = [shim]
        flags = [*strict_flags(fw.real), "-ffp-contract=off", "-fno-math-errno"]
        built = build_shared(
            sources, name=f"{fw.prefix}_hostref", flags=flags, include_dirs=[fw.out_dir], cache_dir=cache_dir
        )
        self.lib = ctypes.CDLL(str(built.library))
        self._mailbox = ctypes.addressof(ctypes.c_char.in_dll(self.lib, "rled_mailbox"))
        self._state = ctypes.addressof(ctypes.c_char.in_dll(self.lib, "rled_state"))
        if routed:
            names = list(routed)

            def call(k: int, x: float) -> float:
                return libm.math(names[k], x)

            self._callback = _CALLBACK(call)  # kept alive as long as the library
            ctypes.c_void_p.in_dll(self.lib, "rled_host_libm").value = ctypes.cast(
                self._callback, ctypes.c_void_p
            ).value
        self._rs = ctypes.sizeof(self._ctype)
        self._off = MAILBOX.offsets(self.n, self._rs)  # the layout the header was generated from

    def _write(self, field: str, values) -> None:
        data = np.asarray(values, dtype=self._dtype).ravel().tobytes()
        ctypes.memmove(self._mailbox + self._off[field], data, len(data))

    def _read(self, addr: int, k: int) -> np.ndarray:
        return np.frombuffer(ctypes.string_at(addr, k * self._rs), dtype=self._dtype).copy()

    def rc(self) -> int:
        """The return code the entry point last wrote into the mailbox."""
        return ctypes.c_int.from_address(self._mailbox + self._off["rc"]).value

    def init(self, q0, qd0) -> int:
        """Run the entry point's init with the initial position ``q0`` and reference ``qd0``; its return code."""
        self._write("q0", q0)
        self._write("qd0", qd0)
        self.lib.rled_target_init()
        return self.rc()

    def step(self, q, dq, current, qd, dqd, ddqd, dddqd, dt: float) -> tuple[int, np.ndarray]:
        """One controller step from the measurements, the reference and ``dt`` [s]: (return code, u)."""
        self._write("meas", np.concatenate([np.ravel(v) for v in (q, dq, current)]))
        self._write("ref", np.concatenate([np.ravel(v) for v in (qd, dqd, ddqd, dddqd)]))
        self._write("dt", [dt])
        self.lib.rled_target_step()
        return self.rc(), self._read(self._mailbox + self._off["u"], self.n)

    def reals(self) -> bytes:
        """The leading fields of the state (xc[2], u, Id, dId, Itilde, check, cur): same layout as
        the image (the fields after them hold pointers, whose size differs)."""
        k = 2 * max(1, self.nxc) + 4 * self.n + 1
        return ctypes.string_at(self._state, k * self._rs + 4)

    def set_reals(self, data: bytes) -> None:
        """Overwrite the entry point's state with the raw bytes ``data`` (as read from a target)."""
        ctypes.memmove(self._state, data, len(data))

    def xc(self) -> np.ndarray:
        """The current controller state xc[cur]."""
        k = 2 * max(1, self.nxc) + 4 * self.n + 1
        cur = ctypes.c_int.from_address(self._state + k * self._rs).value
        return self._read(self._state + cur * max(1, self.nxc) * self._rs, self.nxc)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """u, Id, dId, Itilde of the last evaluation (fields after the double buffer xc[2])."""
        start = self._state + 2 * max(1, self.nxc) * self._rs
        n = self.n
        return {name: self._read(start + k * n * self._rs, n) for k, name in enumerate(("u", "Id", "dId", "Itilde"))}
