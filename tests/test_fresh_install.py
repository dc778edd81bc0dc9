"""FRESH-INSTALL TEST (issue 10, defect 4): the README's install, without the test extra, runs.

What it does: copies the package sources (pyproject.toml, README.md and the four packages, so
the build leaves the checkout untouched) to a temporary directory, creates a new virtual
environment without access to this one's packages, runs the README's ``python -m pip install .``
there (dependencies resolved from pyproject.toml only; pip's download cache is reused, so a warm
CI machine installs from cached wheels), checks that the test extra is absent, and runs the
three commands a new user runs first:

    rled simulate --robot ur5 --laws full --horizon 0.05
    rled verify --robot ur5 --json
    rled codegen --robot panda --law full --out DIR

It is the slowest test of the suite (mostly unpacking wheels; ``--no-compile`` skips byte-compiling
them, and the compiled-code cache of RLED_CACHE_DIR is shared, so the simulator is not rebuilt).
It is marked ``fresh_install``: ``-m "not fresh_install"`` or RLED_SKIP_FRESH_INSTALL=1 skips it
while iterating locally; CI runs it.

Because it is mostly waiting on pip and on child processes, it starts in a background thread as soon
as collection selects it (``conftest.pytest_collection_modifyitems``) and runs beside the rest of the
suite; the test itself waits for it and raises whatever it found. Its environment is copied before
any test runs, so no test's monkeypatching reaches it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import threading
import venv
from concurrent.futures import Future
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [
    pytest.mark.fresh_install,
    pytest.mark.skipif(
        os.environ.get("RLED_SKIP_FRESH_INSTALL") == "1", reason="RLED_SKIP_FRESH_INSTALL=1 (CI runs it)"
    ),
]


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 1200) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)
    assert proc.returncode == 0, (
        f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    )
    return proc


def _fresh_install_and_first_commands(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for package in ("rled", "robot_models", "controllers", "codegen", "studies"):
        shutil.copytree(ROOT / package, source / package, ignore=shutil.ignore_patterns("__pycache__"))
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True, system_site_packages=False)
    py = env_dir / "bin" / "python"
    rled = env_dir / "bin" / "rled"
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    _run(
        [str(py), "-m", "pip", "install", "-q", "--no-compile", "--disable-pip-version-check", "."], cwd=source, env=env
    )
    probe = subprocess.run([str(py), "-c", "import pytest"], capture_output=True, text=True, env=env)
    assert probe.returncode != 0, "the fresh environment has pytest: it is not the README's install"
    # One distinctive import name: the distribution puts nothing into site-packages but rled itself.
    listing = _run([str(py), "-c", _TOP_LEVEL], cwd=tmp_path, env=env)
    assert json.loads(listing.stdout) == ["rled"], listing.stdout

    work = tmp_path / "work"  # not the checkout: the installed package must not see the sources
    work.mkdir()
    sim = _run(
        [str(rled), "simulate", "--robot", "ur5", "--laws", "full", "--horizon", "0.05", "--no-progress"], work, env
    )
    assert "full" in sim.stdout and (work / "rled-simulate" / "metrics.json").is_file()
    metrics = json.loads((work / "rled-simulate" / "metrics.json").read_text())
    assert set(metrics["laws"]) == {"full"}
    ver = _run([str(rled), "verify", "--robot", "ur5", "--json"], work, env)
    report = json.loads(ver.stdout)
    assert report["robot"] == "ur5"
    gen = _run([str(rled), "codegen", "--robot", "panda", "--law", "full", "--out", "panda_full"], work, env)
    assert "panda" in gen.stdout
    names = {p.name for p in (work / "panda_full").iterdir()}
    assert {"Makefile", "example_main.c", "rled-manifest.json"} <= names
    assert any(n.endswith("_casadi.c") for n in names)


_TOP_LEVEL = """
import json, sys
from importlib.metadata import distribution
from pathlib import Path
site = Path(sys.prefix).resolve()
tops = set()
for f in distribution("rled").files:
    parts = Path(f).parts
    if parts[0] == ".." or parts[0].endswith((".dist-info", ".pth")):
        continue  # the console script in bin/, the distribution's own metadata
    tops.add(parts[0].removesuffix(".py"))
print(json.dumps(sorted(tops)))
"""
"""Prints the top-level names the installed distribution put into site-packages (from its RECORD)."""


_OUTCOME: Future = Future()
_STARTED = threading.Lock()


def start_in_background() -> None:
    """Start the install and the first commands once, in a daemon thread (called at collection)."""
    if not _STARTED.acquire(blocking=False):
        return

    def job() -> None:
        tmp = Path(tempfile.mkdtemp(prefix="rled-fresh-install-"))
        try:
            _fresh_install_and_first_commands(tmp)
            _OUTCOME.set_result(None)
        except BaseException as exc:
            _OUTCOME.set_exception(exc)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    threading.Thread(target=job, name="fresh-install", daemon=True).start()


@pytest.mark.slow
def test_plain_pip_install_runs_the_first_commands():
    start_in_background()  # a no-op when collection already started it
    _OUTCOME.result(timeout=3600)
