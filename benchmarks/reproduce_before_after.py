"""The whole ``rled reproduce`` of another git revision and of this tree, side by side, warm cache.

``python -m benchmarks.reproduce_before_after [--ref REV] [--rounds N] [--out FILE.json]``

Exports the tree at ``--ref`` (``git archive``, no worktree) into a temporary directory and runs
``python -m studies.cli reproduce --no-progress`` from each tree in a fresh interpreter (the
export first on ``PYTHONPATH``), ``--rounds`` times with the order alternating, both on the
``RLED_CACHE_DIR`` of the caller (warm after a first untimed run of each: the compiled
libraries are the same when the revisions generate the same C). Per run: wall, user and
system CPU and peak RSS of the child (``os.wait4``), the load average before it; then the
metrics of both are compared (identical apart from wall times) and every .npz array.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
import tomllib
from io import BytesIO
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def export(ref: str, into: Path) -> Path:
    """The tree of ``ref`` unpacked under ``into``, importable from ``PYTHONPATH``: each folder its
    pyproject's ``package-dir`` maps into ``rled`` linked inside ``rled/``. (Without the links only
    ``rled/__init__.py`` came from the export: Python found no ``rled.studies`` there and the
    editable install's finder gave this tree's instead, so both sides ran this tree.)"""
    data = subprocess.run(["git", "archive", ref], cwd=REPO, check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    mapping = tomllib.loads((into / "pyproject.toml").read_text())["tool"]["setuptools"].get("package-dir", {})
    for package, folder in mapping.items():
        parent, _, name = package.rpartition(".")
        if parent == "rled":
            (into / "rled" / name).symlink_to(into / folder, target_is_directory=True)
    if _imported_from(into) != into.resolve():
        raise RuntimeError(f"the export of {ref} in {into} imports rled.studies from {_imported_from(into)}")
    return into


def _imported_from(tree: Path) -> Path:
    """The tree whose ``rled.studies`` a child started with ``tree`` on ``PYTHONPATH`` imports."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    code = "import rled.studies, pathlib; print(pathlib.Path(rled.studies.__file__).resolve().parent.parent)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True, capture_output=True, text=True)
    return Path(out.stdout.strip())


def reproduce(tree: Path, out: Path) -> dict:
    """One ``rled reproduce`` from ``tree`` into ``out``: wall, CPU, peak RSS, load before."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "rled.studies.cli", "reproduce", "--out", str(out), "--no-progress"]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} in {tree} failed: {err[-2000:]}")
    return {
        "wall_s": wall,
        "user_s": usage.ru_utime,
        "sys_s": usage.ru_stime,
        "peak_rss_mb": usage.ru_maxrss / 1024,
        "load_before": load,
    }


def _without_wall(value):
    if isinstance(value, dict):
        return {k: _without_wall(v) for k, v in value.items() if k != "wall_s"}
    if isinstance(value, list):
        return [_without_wall(v) for v in value]
    return value


def same_results(a: Path, b: Path) -> bool:
    """metrics.json equal apart from wall times (key order included) and every .npz array equal."""
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    if list(ma) != list(mb) or _without_wall(ma) != _without_wall(mb):
        return False
    names = sorted(p.name for p in a.glob("*.npz"))
    if names != sorted(p.name for p in b.glob("*.npz")):
        return False
    for name in names:
        with np.load(a / name) as za, np.load(b / name) as zb:
            if sorted(za.files) != sorted(zb.files) or not all(np.array_equal(za[k], zb[k]) for k in za.files):
                return False
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.reproduce_before_after", description=__doc__.split("\n\n")[1]
    )
    parser.add_argument("--ref", default="main", help="the revision to compare with (default main)")
    parser.add_argument("--rounds", type=int, default=3, help="timed runs of each (default 3)")
    parser.add_argument("--out", type=Path, default=None, help="write the runs as JSON here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rled-before-") as tmp:
        work = Path(tmp)
        trees = {"before": export(args.ref, work / "before"), "after": REPO}
        for name, tree in trees.items():  # warm the cache for both
            reproduce(tree, work / f"warm_{name}")
        runs: dict[str, list[dict]] = {"before": [], "after": []}
        for k in range(args.rounds):
            for name in ("before", "after") if k % 2 == 0 else ("after", "before"):
                runs[name].append(reproduce(trees[name], work / f"{name}{k}"))
                print(name, k, json.dumps(runs[name][-1]), flush=True)
        identical = same_results(work / "before0", work / "after0")
    print(f"\n`rled reproduce` of {args.ref} and of this tree, {args.rounds} rounds alternating:\n")
    print("| tree | wall [s] (min / median) | user CPU [s] | sys CPU [s] | peak RSS [MB] | load before |")
    print("|---|---|---|---|---|---|")
    for name, rs in runs.items():
        walls = sorted(r["wall_s"] for r in rs)
        print(
            f"| {name} | {walls[0]:.2f} / {np.median(walls):.2f} | {np.median([r['user_s'] for r in rs]):.2f} | "
            f"{np.median([r['sys_s'] for r in rs]):.2f} | {max(r['peak_rss_mb'] for r in rs):.0f} | "
            + ", ".join(f"{r['load_before']:.1f}" for r in rs)
            + " |"
        )
    ratio = np.median([r["wall_s"] for r in runs["before"]]) / np.median([r["wall_s"] for r in runs["after"]])
    print(
        f"\nbefore / after (median wall): {ratio:.2f}; metrics and time series identical apart from wall "
        f"times: {identical}"
    )
    if args.out:
        args.out.write_text(json.dumps({"ref": args.ref, "runs": runs, "identical": identical}, indent=2) + "\n")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
