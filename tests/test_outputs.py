"""Output directories the toolkit owns (issue 10, defects 1 and 2): nothing of the user's is lost.

Through the real ``rled`` entry point: ``codegen --all`` and ``codegen --law`` next to a user's
files, ``reproduce`` rerun over an earlier result (stale files, user edits), two runs into one
target at once; through the public API (``studies.outputs``): interruption and concurrency.
The oracle is a byte-for-byte snapshot of every file the user had.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rled.studies.results.owned_output import MANIFEST_NAME, OutputDirError, owned_output


def _rled(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    assert exe, "the rled console script is not installed next to this Python"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=600, cwd=cwd, env=env)


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file (bytes) and directory (None) under ``root``, by relative path."""
    out: dict[str, bytes | None] = {}
    for p in sorted(root.rglob("*")):
        out[p.relative_to(root).as_posix()] = p.read_bytes() if p.is_file() else None
    return out


def _user_tree(root: Path) -> None:
    (root / "src").mkdir(parents=True)
    (root / "src" / "controller.c").write_text("int main(void) { return 0; }\n")
    (root / ".git").mkdir()
    (root / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (root / "README.md").write_text("# my firmware\n")


@pytest.mark.slow
def test_codegen_all_refuses_a_users_directory_and_keeps_every_file(tmp_path):
    out = tmp_path / "fw"
    _user_tree(out)
    before = snapshot(tmp_path)
    proc = _rled("codegen", "--all", "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "not created by rled" in proc.stderr and "--force" in proc.stderr and str(out) in proc.stderr
    assert snapshot(tmp_path) == before
    # --force writes beside the user's files but still refuses to replace the user's README.md.
    proc = _rled("codegen", "--all", "--out", str(out), "--force")
    assert proc.returncode == 2 and "README.md" in proc.stderr, proc.stderr
    assert snapshot(tmp_path) == before
    (out / "README.md").unlink()
    kept = snapshot(tmp_path)
    proc = _rled("codegen", "--all", "--out", str(out), "--force")
    assert proc.returncode == 0, proc.stderr
    after = snapshot(tmp_path)
    assert all(after[k] == v for k, v in kept.items()), "a user's file changed"
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["command"] == "rled codegen --all"
    assert "README.md" in manifest["files"] and not any(f.startswith(("src", ".git")) for f in manifest["files"])
    # Now the directory is rled's: a rerun replaces its own files and keeps the user's.
    (out / "src" / "more.c").write_text("/* added later */\n")
    kept = snapshot(tmp_path)
    proc = _rled("codegen", "--all", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert snapshot(tmp_path) == kept


@pytest.mark.slow
def test_codegen_law_never_overwrites_a_users_makefile(tmp_path):
    out = tmp_path / "law"
    out.mkdir()
    (out / "Makefile").write_text("all:\n\techo mine\n")
    (out / "example_main.c").write_text("/* mine */\n")
    before = snapshot(tmp_path)
    for extra in ((), ("--force",)):
        proc = _rled("codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", str(out), *extra)
        assert proc.returncode == 2, proc.stderr
        assert ("Makefile" in proc.stderr) if extra else ("not created by rled" in proc.stderr)
        assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_rerun_replaces_its_own_files_only(tmp_path):
    """Stale laws of an earlier run vanish, a user's notes stay, a user-edited result is not overwritten."""
    out = tmp_path / "run"
    common = ["--out", str(out), "--horizon", "0.01", "--no-halving", "--no-progress"]
    proc = _rled("reproduce", *common, "--laws", "full", "simplified")
    assert proc.returncode == 0, proc.stderr
    assert (out / "timeseries_simplified.npz").is_file()
    (out / "notes.txt").write_text("my notes\n")
    proc = _rled("reproduce", *common, "--laws", "full")
    assert proc.returncode == 0, proc.stderr
    assert not (out / "timeseries_simplified.npz").exists(), "a stale file of the earlier run was left"
    assert (out / "notes.txt").read_text() == "my notes\n"
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert set(manifest["files"]) == {p.name for p in out.iterdir()} - {MANIFEST_NAME, "notes.txt"}
    # A result the user edited is theirs now: refused without --force, replaced with it.
    (out / "metrics.json").write_text('{"edited": true}\n')
    before = snapshot(tmp_path)
    proc = _rled("reproduce", *common, "--laws", "full")
    assert proc.returncode == 2 and "metrics.json" in proc.stderr, proc.stderr
    assert snapshot(tmp_path) == before
    proc = _rled("reproduce", *common, "--laws", "full", "--force")
    assert proc.returncode == 0, proc.stderr
    assert "edited" not in (out / "metrics.json").read_text()
    assert (out / "notes.txt").read_text() == "my notes\n"


@pytest.mark.slow
def test_refusal_comes_before_the_simulation(tmp_path):
    out = tmp_path / "data"
    out.mkdir()
    (out / "metrics.json").write_text("{}\n")
    proc = _rled("-v", "reproduce", "--out", str(out), "--horizon", "0.01", "--laws", "full")
    assert proc.returncode == 2 and "not created by rled" in proc.stderr
    assert "simulating" not in proc.stderr and "compiling" not in proc.stderr


def test_an_interrupted_write_leaves_the_previous_result(tmp_path):
    out = tmp_path / "out"
    with owned_output(out, "test") as staging:
        (staging / "a.txt").write_text("first")
    before = snapshot(tmp_path)
    for error in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(error)):
            with owned_output(out, "test") as staging:
                (staging / "a.txt").write_text("second, half written")
                raise error
        assert snapshot(tmp_path) == before, "an interrupted run changed the target or left files beside it"


def test_foreign_directory_and_file_targets_are_refused_by_the_api(tmp_path):
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "x").write_text("x")
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    with pytest.raises(OutputDirError, match="not created by rled"):
        with owned_output(tmp_path / "foreign", "test"):
            pytest.fail("the body must not run")
    with pytest.raises(OutputDirError, match="not a directory"):
        with owned_output(tmp_path / "afile", "test"):
            pytest.fail("the body must not run")
    assert snapshot(tmp_path) == before


def _writer(target: str, tag: str, barrier) -> None:
    barrier.wait()
    with owned_output(target, f"writer {tag}") as staging:
        for i in range(40):
            (staging / f"f{i:02d}.txt").write_text(tag)
            time.sleep(0.002)


def test_concurrent_runs_into_one_target_one_wins_whole(tmp_path):
    target = tmp_path / "shared"
    for _attempt in range(3):
        ctx = multiprocessing.get_context("fork")
        barrier = ctx.Barrier(4)
        procs = [ctx.Process(target=_writer, args=(str(target), f"w{k}", barrier)) for k in range(4)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
        assert [p.exitcode for p in procs] == [0, 0, 0, 0]
        contents = {p.read_text() for p in target.glob("f*.txt")}
        assert len(list(target.glob("f*.txt"))) == 40 and len(contents) == 1, f"mixed result {contents}"
        manifest = json.loads((target / MANIFEST_NAME).read_text())
        assert manifest["command"] == f"writer {contents.pop()}"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["shared"], "a working directory was left behind"


@pytest.mark.slow
def test_two_cli_runs_into_one_target_one_wins_whole(tmp_path):
    out = tmp_path / "law"
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    procs = [
        subprocess.Popen(
            [exe, "codegen", "--robot", "two_link_benchmark", "--law", law, "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for law in ("full", "simplified")
    ]
    results = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
    assert [r[2] for r in results] == [0, 0], results
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    winner = "full" if "--law full" in manifest["command"] else "simplified"
    names = {p.name for p in out.iterdir()} - {MANIFEST_NAME}
    assert names == set(manifest["files"])
    assert all(winner in n for n in names if n.endswith((".c", ".h")) and n != "example_main.c"), names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["law"]
