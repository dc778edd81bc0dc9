"""Hostile inputs, round two (issue 23, defects 1, 3, 4 and ``--out .``): a manifest is data.

Every case runs the installed ``rled`` in its own sandbox that holds an earlier rled output
``out/`` and the user's files around it. The manifest is forged the strongest way (its own
digest recomputed), so only the confinement and the per-file hash check stand between it and the
user's files. Each case asserts the exit code, the one-line message and a byte-and-mode snapshot
of everything outside the target (for refusals: of the whole sandbox).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import rled_command, snapshot

from rled.studies.results.manifest import DIGEST_KEY, MANIFEST_NAME, manifest_digest

CODEGEN = ["codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", "out"]
SIMULATE = ["simulate", "--robot", "two_link_benchmark", "--laws", "full", "--horizon", "0.01", "--no-progress",
            "--out", "out"]  # fmt: skip
REPRODUCE = ["reproduce", "--laws", "full", "--no-halving", "--horizon", "0.01", "--no-progress", "--out", "out"]


def rled(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = rled_command()[0]
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=600, cwd=cwd)


def one_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def forge(out: Path, edit, recompute: bool = True) -> None:
    """Edit ``out``'s manifest with ``edit(manifest)``; recompute its digest like a careful forger."""
    path = out / MANIFEST_NAME
    manifest = json.loads(path.read_text())
    edit(manifest)
    if recompute:
        manifest[DIGEST_KEY] = manifest_digest(manifest)
    path.write_text(json.dumps(manifest))


@pytest.fixture(scope="module")
def earlier(tmp_path_factory) -> Path:
    """A directory holding ``out/``, an earlier ``rled codegen`` output, and the user's files."""
    root = tmp_path_factory.mktemp("earlier")
    proc = rled(*CODEGEN, cwd=root)
    assert proc.returncode == 0, proc.stderr
    (root / "victim.txt").write_text("precious\n")
    (root / "home").mkdir()
    (root / "home" / "notes.txt").write_text("secret\n")
    (root / "other").mkdir()
    (root / "other" / "metrics.json").write_text('{"mine": 1}\n')
    return root


@pytest.fixture
def box(earlier, tmp_path) -> Path:
    root = tmp_path / "box"
    shutil.copytree(earlier, root, symlinks=True)
    return root


def _outside_names(root: Path) -> dict[str, object]:
    return {
        "../victim.txt": lambda m: m["files"].__setitem__("../victim.txt", sha(root / "victim.txt")),
        "absolute": lambda m: m["files"].__setitem__(
            str(root / "home" / "notes.txt"), sha(root / "home" / "notes.txt")
        ),
        "through-a-subdirectory": lambda m: m["files"].__setitem__(
            "two_link_benchmark_full_double/../../victim.txt", sha(root / "victim.txt")
        ),
        "other-output": lambda m: m["files"].__setitem__("../other/metrics.json", sha(root / "other" / "metrics.json")),
        "dot-part": lambda m: m["files"].__setitem__("./Makefile", m["files"]["Makefile"]),
        "empty-part": lambda m: m["files"].__setitem__("a//b", "0" * 64),
    }


OUTSIDE = ("../victim.txt", "absolute", "through-a-subdirectory", "other-output", "dot-part", "empty-part")


@pytest.mark.slow
@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
@pytest.mark.parametrize("kind", OUTSIDE)
def test_a_manifest_naming_a_path_outside_the_target_is_refused(box, kind, force):
    forge(box / "out", _outside_names(box)[kind])
    before = snapshot(box)
    proc = rled(*CODEGEN, *(["--force"] if force else []), cwd=box)
    assert proc.returncode == 2, proc.stderr
    assert re.search(r"rled-manifest\.json lists .*not a plain relative path inside out.*move out away", one_line(proc))
    assert snapshot(box) == before


@pytest.mark.parametrize("command", [SIMULATE, REPRODUCE], ids=["simulate", "reproduce"])
def test_every_command_refuses_the_forged_manifest_before_any_work(box, command):
    forge(box / "out", _outside_names(box)["../victim.txt"])
    before = snapshot(box)
    for extra in ([], ["--force"]):
        proc = rled("-v", *command, *extra, cwd=box)
        assert proc.returncode == 2, proc.stderr
        assert "'../victim.txt', which is not a plain relative path" in proc.stderr
        assert "simulating" not in proc.stderr and "compiling" not in proc.stderr
        assert snapshot(box) == before


@pytest.mark.slow
@pytest.mark.parametrize("how", ["entry-added", "digest-removed", "file-hash-changed", "truncated-files"])
def test_an_edited_manifest_is_detected_and_refused(box, how):
    edits = {
        "entry-added": lambda m: m["files"].__setitem__("../victim.txt", sha(box / "victim.txt")),
        "digest-removed": lambda m: m.pop(DIGEST_KEY),
        "file-hash-changed": lambda m: m["files"].__setitem__("Makefile", "0" * 64),
        "truncated-files": lambda m: m.__setitem__("files", {}),
    }
    forge(box / "out", edits[how], recompute=False)
    before = snapshot(box)
    for extra in ([], ["--force"]):
        proc = rled(*CODEGEN, *extra, cwd=box)
        assert proc.returncode == 2, proc.stderr
        assert re.search(r"out/rled-manifest\.json was edited since rled wrote it .*move out away", one_line(proc))
        assert snapshot(box) == before


def test_a_manifest_that_is_a_symlink_is_not_followed(box):
    (box / "elsewhere.json").write_bytes((box / "out" / MANIFEST_NAME).read_bytes())
    (box / "out" / MANIFEST_NAME).unlink()
    (box / "out" / MANIFEST_NAME).symlink_to("../elsewhere.json")
    before = snapshot(box)
    proc = rled(*CODEGEN, "--force", cwd=box)
    assert proc.returncode == 2 and re.search(r"rled-manifest\.json is not a regular file", one_line(proc))
    assert snapshot(box) == before


@pytest.mark.slow
def test_a_listed_file_reached_through_a_symlinked_directory_is_kept(box):
    """``sub/user.txt`` is a plain name, but ``out/sub`` links outside: the file is not rled's."""
    (box / "outside").mkdir()
    (box / "outside" / "user.txt").write_text("mine\n")
    (box / "out" / "sub").symlink_to("../outside")
    forge(box / "out", lambda m: m["files"].__setitem__("sub/user.txt", sha(box / "outside" / "user.txt")))
    before = snapshot(box, exclude="out")
    proc = rled(*CODEGEN, "--force", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(box, exclude="out") == before
    assert (box / "out" / "sub").is_symlink() and (box / "out" / "sub" / "user.txt").read_text() == "mine\n"


def test_a_listed_symlink_is_never_removed_nor_its_target(box):
    """``link.txt`` in out/ points at ../victim.txt and is listed with the victim's hash."""
    (box / "out" / "link.txt").symlink_to("../victim.txt")
    forge(box / "out", lambda m: m["files"].__setitem__("link.txt", sha(box / "victim.txt")))
    before = snapshot(box, exclude="out")
    proc = rled(*CODEGEN, "--force", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(box, exclude="out") == before
    assert os.readlink(box / "out" / "link.txt") == "../victim.txt"


@pytest.mark.slow
def test_force_keeps_an_earlier_file_the_user_edited(box):
    """Defect 4 (M15/M16): the new run does not write the edited file; it is kept, with or without --force."""
    edited = box / "out" / "two_link_benchmark_full.c"
    edited.write_text(edited.read_text() + "/* my annotation */\n")
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "simplified", "--out", "out", "--force", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert edited.read_text().endswith("/* my annotation */\n")
    assert "two_link_benchmark_full.c was changed since rled wrote it; it is kept" in proc.stderr
    assert not (box / "out" / "two_link_benchmark_full.h").exists()  # the unchanged stale file went
    assert "two_link_benchmark_full.c" not in json.loads((box / "out" / MANIFEST_NAME).read_text())["files"]
    for extra in ([], ["--force"]):  # it is the user's file now: kept by every later run
        proc = rled(*CODEGEN[:4], "torque_level", "--out", "out", *extra, cwd=box)
        assert proc.returncode == 0, proc.stderr
        assert edited.read_text().endswith("/* my annotation */\n")


def test_force_refuses_to_replace_an_earlier_file_the_user_edited(box):
    (box / "out" / "Makefile").write_text("all:\n\techo mine\n")
    before = snapshot(box)
    proc = rled(*CODEGEN, "--force", cwd=box)
    assert proc.returncode == 2, proc.stderr
    assert re.search(r"out holds Makefile, which rled did not write \(or which was changed since\).*move them away",
                     one_line(proc))  # fmt: skip
    assert snapshot(box) == before


@pytest.mark.slow
def test_out_a_symlink_to_a_users_directory_with_force_writes_into_it_and_empties_nothing(box):
    """Defect 3 (M10/M11): the link is resolved once; the user's file and the link stay."""
    (box / "mydata").mkdir()
    (box / "mydata" / "user.txt").write_text("precious\n")
    (box / "link").symlink_to("mydata")
    before = snapshot(box)
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", "link", cwd=box)
    assert proc.returncode == 2 and re.search(r"mydata is not empty and was not created by rled", one_line(proc))
    assert snapshot(box) == before
    before = snapshot(box, exclude="mydata")
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", "link", "--force", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(box, exclude="mydata") == before  # the link itself is unchanged, nothing left beside
    assert (box / "mydata" / "user.txt").read_text() == "precious\n"
    assert (box / "mydata" / MANIFEST_NAME).is_file() and (box / "mydata" / "Makefile").is_file()


@pytest.mark.slow
def test_out_a_symlink_to_an_earlier_output_replaces_it_in_place(box):
    """Defect 3 (M12): runs/r1 holds an earlier output and the user's notes; out -> runs/r1."""
    (box / "runs").mkdir()
    os.rename(box / "out", box / "runs" / "r1")
    (box / "runs" / "r1" / "NOTES.txt").write_text("my notes\n")
    (box / "out").symlink_to("runs/r1")
    before = snapshot(box, exclude="runs/r1")
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "simplified", "--out", "out", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(box, exclude="runs/r1") == before
    r1 = box / "runs" / "r1"
    assert (r1 / "NOTES.txt").read_text() == "my notes\n"
    assert (r1 / "two_link_benchmark_simplified.c").is_file() and not (r1 / "two_link_benchmark_full.c").exists()
    assert "--law simplified" in json.loads((r1 / MANIFEST_NAME).read_text())["command"]


def test_out_a_dangling_symlink_is_refused(box):
    (box / "dangling").symlink_to("nowhere")
    before = snapshot(box)
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", "dangling", cwd=box)
    assert proc.returncode == 2 and re.search(r"dangling is a symlink to .*nowhere, which is not an existing directory",
                                              one_line(proc))  # fmt: skip
    assert snapshot(box) == before


@pytest.mark.slow
@pytest.mark.parametrize("out", [".", "", "..", "./", "out/.."], ids=["dot", "empty", "dotdot", "dot-slash", "up"])
@pytest.mark.parametrize("command", [CODEGEN[:-1], SIMULATE[:-1]], ids=["codegen", "simulate"])
def test_out_the_current_directory_is_refused_up_front(tmp_path, out, command):
    """X02-X04: refused before any work, in an empty directory and inside an earlier output."""
    before = snapshot(tmp_path)
    proc = rled(*command, out, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert re.search(r"is not a directory rled can own .*--out rled-out", one_line(proc))
    assert snapshot(tmp_path) == before


def test_out_the_working_directory_by_its_absolute_path_is_refused(box):
    before = snapshot(box)
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", str(box / "out"),
                cwd=box / "out")  # fmt: skip
    assert proc.returncode == 2 and re.search(r"is the working directory or holds it", one_line(proc))
    assert snapshot(box) == before


@pytest.mark.slow
def test_a_clean_rerun_still_replaces_its_own_files(box):
    """The oracle: without tampering, a rerun replaces the earlier result and touches nothing else."""
    before = snapshot(box, exclude="out")
    proc = rled("codegen", "--robot", "two_link_benchmark", "--law", "simplified", "--out", "out", cwd=box)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(box, exclude="out") == before
    names = {p.name for p in (box / "out").iterdir()}
    assert "two_link_benchmark_simplified.c" in names and "two_link_benchmark_full.c" not in names
    manifest = json.loads((box / "out" / MANIFEST_NAME).read_text())
    assert manifest[DIGEST_KEY] == manifest_digest(manifest)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_the_staging_directory_of_a_dead_run_is_removed_by_the_next_run(box):
    """X06: SIGTERM left .out.rled-tmp-<pid>-* (5.7 MB); a later run into out removes it, and
    keeps a live run's staging and everything else."""
    dead = box / f".out.rled-tmp-{_dead_pid()}-k2j4h5g6"
    dead.mkdir()
    (dead / "timeseries_full.npz").write_bytes(b"\0" * 4096)
    live = box / f".out.rled-tmp-{os.getpid()}-a1b2c3d4"  # this test process is alive: not touched
    live.mkdir()
    (box / ".out.rled-tmp-notapid").mkdir()  # not a name rled makes: not touched
    before = snapshot(box, exclude="out")
    proc = rled(*CODEGEN, cwd=box)
    assert proc.returncode == 0, proc.stderr
    after = snapshot(box, exclude="out")
    assert not dead.exists() and live.is_dir() and (box / ".out.rled-tmp-notapid").is_dir()
    assert {k: v for k, v in before.items() if not k.startswith(dead.name)} == after


def test_the_build_folder_of_a_killed_compile_is_removed_from_the_cache(tmp_path):
    """Y07: SIGKILL during a compile left .<name>-objects-<pid>-* in the cache entry."""
    from rled.codegen.compiler import build_shared

    src = tmp_path / "f.c"
    src.write_text("double f(double x);\ndouble f(double x) { return 2.0 * x; }\n")
    cache = tmp_path / "cache"
    built = build_shared([src], name="f", cache_dir=cache)
    pid = _dead_pid()
    objects = built.library.parent / f".f-objects-{pid}-x1y2z3"
    objects.mkdir()
    (objects / "0_f.o").write_bytes(b"\0" * 64)
    half = built.library.parent / f".libf.{pid}.so"
    half.write_bytes(b"\0" * 64)
    again = build_shared([src], name="f", cache_dir=cache)
    assert again.cached and not objects.exists() and not half.exists()


@pytest.mark.slow
def test_sigterm_removes_the_working_directory_and_keeps_the_previous_result(box):
    """X06: SIGTERM to rled simulate left .out.rled-tmp-* (5.7 MB); now it cleans up like Ctrl-C, exit 143."""
    import signal
    import time

    before = snapshot(box)
    exe = rled_command()[0]
    proc = subprocess.Popen([exe, "-v", "simulate", "--robot", "two_link_benchmark", "--laws", "full", "--horizon", "30",
                             "--no-progress", "--out", "out"], cwd=box, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    deadline = time.monotonic() + 300
    for line in proc.stderr:
        if "simulating" in line or time.monotonic() > deadline:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("rled simulate: terminated; nothing was written")
    assert snapshot(box) == before, "the terminated run left something or changed the previous result"
