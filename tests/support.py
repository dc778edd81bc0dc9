"""What several test modules share and is not a fixture: the installed ``rled`` command.

Fixtures live in ``conftest.py``; this module holds the plain helpers that tests import.
"""

from __future__ import annotations

import importlib.util
import math
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np

import rled


def rled_command() -> list[str]:
    """The ``rled`` console script installed next to this Python (the real entry point)."""
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    if exe is None:
        raise RuntimeError("the rled console script is not installed next to this Python: pip install -e .")
    return [exe]


def ctrl_c_as_in_a_terminal() -> None:
    """``preexec_fn`` of a child that a test interrupts with SIGINT: Ctrl-C's default action, as a
    terminal gives it. A shell without job control starts background commands with SIGINT ignored;
    a Python child inherits that, never raises KeyboardInterrupt, and the test saw a run finish
    normally instead of its interrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_rled(
    *args: str, cwd: Path | str | None = None, env: Mapping[str, str] | None = None, timeout: float = 900
) -> subprocess.CompletedProcess:
    """``rled ARGS`` as a user runs it: exit code, stdout and stderr captured as text."""
    return subprocess.run(
        [*rled_command(), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=None if env is None else dict(env),
        check=False,
    )


def package_dirs() -> dict[str, Path]:
    """Each installed package of rled and the folder it comes from (the pyproject mapping)."""
    dirs = {"rled": Path(rled.__file__).parent}
    for name in ("robot_models", "controllers", "codegen", "studies"):
        spec = importlib.util.find_spec(f"rled.{name}")
        if spec is None or not spec.submodule_search_locations:
            raise RuntimeError(f"rled.{name} is not installed as a package: pip install -e .")
        dirs[f"rled.{name}"] = Path(next(iter(spec.submodule_search_locations)))
    return dirs


def rled_modules() -> dict[str, Path]:
    """Every module of the package by dotted name (``__init__`` as its package's name)."""
    found: dict[str, Path] = {}
    for package, folder in package_dirs().items():
        for path in sorted(folder.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            if package == "rled" and path.parent != folder:
                continue
            parts = [*package.split("."), *path.relative_to(folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def snapshot(root: Path, exclude: str | None = None) -> dict[str, tuple]:
    """Every entry under ``root`` (not following symlinks): bytes or link target, and mode;
    entries under ``root/exclude`` are left out. Hostile-input tests compare a snapshot of
    everything outside the target before and after a run."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            if exclude is not None and (rel == exclude or rel.startswith(exclude + "/")):
                continue
            st = p.lstat()
            if p.is_symlink():
                content: object = ("link", os.readlink(p))
            elif p.is_file():
                content = p.read_bytes()
            else:
                content = None
            out[rel] = (content, st.st_mode)
    return out


def relative_deviation(actual: np.ndarray, expected: np.ndarray) -> float:
    """The largest deviation of ``actual`` from ``expected``, each column relative to the column's
    largest magnitude (1 where it is 0)."""
    scale = np.max(np.abs(expected), axis=0)
    scale[scale == 0] = 1.0
    return float(np.max(np.abs(actual - expected) / scale))


def closed_loop_deviations(result: Mapping[str, np.ndarray], run: Mapping[str, np.ndarray], n: int) -> dict[str, float]:
    """A closed-loop FMU's outputs (an FMPy result: ``time``, ``q[1]`` ...) against an
    ``rled simulate`` time series (``t``; ``x`` = [q, dq, I, ...]; ``y`` = [u, Id, Itilde, ..., qd, ...]):
    the largest absolute time difference and the :func:`relative_deviation` of q, dq, I, u and e = q - qd."""
    x, y = run["x"], run["y"]
    out = {"time": float(np.max(np.abs(np.asarray(result["time"]) - run["t"])))}
    for name, expected in (
        ("q", x[:, :n]),
        ("dq", x[:, n : 2 * n]),
        ("I", x[:, 2 * n : 3 * n]),
        ("u", y[:, :n]),
        ("e", x[:, :n] - y[:, 4 * n : 5 * n]),
    ):
        got = np.stack([result[f"{name}[{i + 1}]"] for i in range(n)], axis=1)
        out[name] = relative_deviation(got, expected)
    return out


def fmu_unit(robot: str, law: str, unit: str, fmi: str, out: Path, *extra: str) -> Path:
    """``rled fmu --robot ROBOT --law LAW --unit UNIT --fmi FMI --out OUT EXTRA...`` through the real
    entry point (``rled.studies.cli.main``, in this process); the unit written, or RuntimeError with
    the command's error line."""
    import contextlib
    import io

    from rled.studies.cli import main

    argv = ["fmu", "--robot", robot, "--law", law, "--unit", unit, "--fmi", fmi, "--out", str(out), *extra]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"rled {' '.join(argv)} exited {code}: {err.getvalue().strip()[-500:]}")
    (path,) = Path(out).glob("*.fmu")
    return path


def random_boxes(rng: np.random.Generator, n: int, widths: tuple[float, ...] = (1e-3, 0.1, 1.0, 3.0)) -> list:
    """Random boxes of several widths plus boxes straddling 0 and +-pi/2 in every coordinate."""
    out = []
    for w in widths:
        c = rng.uniform(-2.5, 2.5, n)
        out.append((c - w / 2, c + w / 2))
    for centre in (0.0, math.pi / 2, -math.pi / 2):
        for w in (1e-3, 0.3):
            c = np.full(n, centre) + rng.uniform(-w / 4, w / 4, n)
            out.append((c - w / 2, c + w / 2))
    return out
