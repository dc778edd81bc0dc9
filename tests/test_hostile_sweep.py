"""Hostile inputs, round two (issue 23, defects 5, 6, 11 and R07/R10/R21): sweeps that verify
what they resume and dimensions checked against the robot.

Through ``rled.studies.cli.main`` (the ``rled`` entry point in this process: the same parser and
error boundary, without an interpreter start per case), serial (``--workers 0``). Each case
asserts the exit code, the one-line message naming the file or key, and a byte-and-mode snapshot
of the sandbox (for refusals: all of it, the sweep's directory included).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from support import ctrl_c_as_in_a_terminal, rled_command, snapshot

from rled.studies.cli import main

TINY = """
[base]
horizon = 0.02
[sweep]
mode = "monte_carlo"
samples = 4
seed = {seed}
batch_size = 2
laws = ["simplified", "torque_level"]
metrics = ["rms_error", "max_abs_error"]
[dimensions]
load_mass = {{ distribution = "uniform", low = 0.0, high = 60.0 }}
"""


def sweep(*args: str, cwd: Path) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["sweep", *args, "--no-progress", "--workers", "0"])
    finally:
        os.chdir(here)
    return code, out.getvalue(), err.getvalue()


def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1, err
    return lines[0]


def rows(path: Path) -> list[dict]:
    return [{k: ("NaN" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in pq.read_table(path).to_pylist()]  # fmt: skip


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A sandbox with two finished sweeps: ``sw`` (seed 11) and ``other`` (seed 12)."""
    root = tmp_path_factory.mktemp("sweeps")
    (root / "tiny.toml").write_text(TINY.format(seed=11))
    (root / "seed12.toml").write_text(TINY.format(seed=12))
    for spec, out in (("tiny.toml", "sw"), ("seed12.toml", "other")):
        code, _, err = sweep(spec, "--out", out, cwd=root)
        assert code == 0, err
    return root


@pytest.fixture
def box(finished, tmp_path) -> Path:
    root = tmp_path / "box"
    shutil.copytree(finished, root)
    return root


def _forget_batch(out: Path, batch: int, keep_file: bool = False) -> None:
    """As if the sweep died before batch ``batch`` was finished: no file, no recorded hash."""
    if not keep_file:
        (out / "batches" / f"batch_{batch:05d}.parquet").unlink()
    manifest = json.loads((out / "sweep.json").read_text())
    manifest["batch_sha256"].pop(str(batch))
    (out / "sweep.json").write_text(json.dumps(manifest, indent=2))


def _two_batches(box: Path) -> None:
    b0, b1 = (pq.read_table(box / "sw" / "batches" / f"batch_0000{k}.parquet") for k in (0, 1))
    both = pa.concat_tables([b0, b1.cast(b0.schema)]).replace_schema_metadata(b1.schema.metadata)
    pq.write_table(both, box / "sw" / "batches" / "batch_00001.parquet")


def _corrupt_pages(box: Path) -> None:
    path = box / "sw" / "batches" / "batch_00001.parquet"
    data = bytearray(path.read_bytes())
    for i in range(8, min(len(data) // 2, 400)):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


TAMPER = {
    # R05: a copy of another batch in place of a finished one
    "copy-of-another-batch": (
        lambda box: shutil.copyfile(box / "sw/batches/batch_00000.parquet", box / "sw/batches/batch_00001.parquet"),
        r"batch_00001\.parquet has SHA-256 .*not the recorded",
    ),
    # R05, the batch never finished: no recorded hash, the copy's own metadata gives it away
    "copy-into-an-unfinished-slot": (
        lambda box: (
            _forget_batch(box / "sw", 1),
            shutil.copyfile(box / "sw/batches/batch_00000.parquet", box / "sw/batches/batch_00001.parquet"),
        ),
        r"batch_00001\.parquet was written by another sweep or for another batch",
    ),
    # R06: the same batch of a sweep with another seed
    "batch-of-another-seed": (
        lambda box: shutil.copyfile(box / "other/batches/batch_00001.parquet", box / "sw/batches/batch_00001.parquet"),
        r"batch_00001\.parquet has SHA-256",
    ),
    "other-seed-into-an-unfinished-slot": (
        lambda box: (
            _forget_batch(box / "sw", 1),
            shutil.copyfile(box / "other/batches/batch_00001.parquet", box / "sw/batches/batch_00001.parquet"),
        ),
        r"batch_00001\.parquet was written by another sweep",
    ),
    # R24: a file holding two batches' rows
    "two-batches-rows": (_two_batches, r"batch_00001\.parquet has SHA-256"),
    "two-batches-rows-unrecorded": (
        lambda box: (_two_batches(box), _forget_batch(box / "sw", 1, keep_file=True)),
        r"batch_00001\.parquet holds samples \[0, 1, 2, 3\], not \[2, 3\]",
    ),
    # R07: intact footer, damaged pages
    "corrupted-pages": (_corrupt_pages, r"batch_00001\.parquet has SHA-256 .*damaged"),
}


@pytest.mark.slow
@pytest.mark.parametrize("how", list(TAMPER))
def test_resume_refuses_a_batch_it_did_not_write_and_names_it(box, how):
    tamper, pattern = TAMPER[how]
    tamper(box)
    before = snapshot(box)
    code, _, err = sweep("tiny.toml", "--out", "sw", "--resume", cwd=box)
    assert code == 2, err
    line = one_line(err)
    assert re.search(pattern, line), line
    assert "move it away" in line
    assert snapshot(box) == before


@pytest.mark.slow
def test_resume_after_an_unfinished_batch_completes_identically(box, finished):
    """The oracle of the table above: the honest interruption resumes to the same table."""
    _forget_batch(box / "sw", 1)
    code, out, err = sweep("tiny.toml", "--out", "sw", "--resume", cwd=box)
    assert code == 0, err
    assert rows(box / "sw" / "results.parquet") == rows(finished / "sw" / "results.parquet")


def test_resume_after_batches_was_removed_completes(box, finished):
    """R21: formerly "Failed to open local file …tmp"."""
    shutil.rmtree(box / "sw" / "batches")
    code, out, err = sweep("tiny.toml", "--out", "sw", "--resume", cwd=box)
    assert code == 0, err
    assert rows(box / "sw" / "results.parquet") == rows(finished / "sw" / "results.parquet")


def test_resume_with_an_edited_plan_is_refused(box):
    """R10: formerly an IndexError (exit 1)."""
    manifest = json.loads((box / "sw" / "sweep.json").read_text())
    manifest["batches"] = [[0, 2]]
    (box / "sw" / "sweep.json").write_text(json.dumps(manifest))
    before = snapshot(box)
    code, _, err = sweep("tiny.toml", "--out", "sw", "--resume", cwd=box)
    assert code == 2, err
    assert re.search(r"sw/sweep\.json was edited .*new --out", one_line(err))
    assert snapshot(box) == before


@pytest.mark.slow
def test_resume_removes_the_temporary_batch_of_a_dead_sweep(box, finished):
    """R20: kill -9 leaves batches/.batch_00001.parquet.tmp<pid>; the next run into sw removes it."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leftover = box / "sw" / "batches" / f".batch_00001.parquet.tmp{dead.pid}"
    leftover.write_bytes(b"half a batch")
    alive = box / "sw" / "batches" / f".batch_00000.parquet.tmp{os.getppid()}"  # a live process's: kept
    alive.write_bytes(b"in flight")
    _forget_batch(box / "sw", 1)
    code, _, err = sweep("tiny.toml", "--out", "sw", "--resume", cwd=box)
    assert code == 0, err
    assert not leftover.exists() and alive.exists()
    assert rows(box / "sw" / "results.parquet") == rows(finished / "sw" / "results.parquet")


@pytest.mark.parametrize("spec, pattern", [
    ('[base]\nhorizon = 0.02\n[sweep]\nmode = "grid"\nlaws = ["full"]\n[dimensions]\nrel_R_joint3 = [-0.9, 5.0]\n',
     r"dimensions\.rel_R_joint3: two_link_benchmark has 2 joints .*joint 3 does not exist; use rel_R_joint1\.\.2"),
    ('[base]\nhorizon = 0.02\nq0_deg = [0.0, 10.0, 20.0]\n[sweep]\nsamples = 2\nlaws = ["full"]\n[dimensions]\n'
     'kappa = { distribution = "uniform", low = 6.0, high = 8.0 }\n',
     r"base\.q0_deg has 3 entries but two_link_benchmark has 2 joints"),
], ids=["joint-beyond-the-robot", "q0-of-another-length"])  # fmt: skip
def test_dimensions_are_checked_against_the_robot_before_anything_runs(tmp_path, spec, pattern):
    """S17 (swept, reported, changed nothing) and S19 (every row invalid, exit 0)."""
    (tmp_path / "s.toml").write_text(spec)
    before = snapshot(tmp_path)
    code, _, err = sweep("s.toml", "--out", "o", cwd=tmp_path)
    assert code == 2, err
    assert re.search(pattern, one_line(err)), err
    assert snapshot(tmp_path) == before


GRID_1E10 = (
    '[base]\nhorizon = 0.02\n[sweep]\nmode = "grid"\nlaws = ["full"]\n[dimensions]\n'
    "kappa = { start = 1.0, stop = 2.0, num = 100000 }\ngamma = { start = 1.0, stop = 2.0, num = 100000 }\n"
)


@pytest.mark.parametrize("spec, extra, pattern", [
    (TINY.format(seed=1), ["--samples", "1000000000"],
     r"1,000,000,000 samples x 2 laws exceeds --max-samples 100,000; lower --samples .*raise --max-samples"),
    (GRID_1E10, [], r"10,000,000,000 grid points x 1 laws exceeds --max-samples 100,000"),
    (GRID_1E10, ["--samples", "2", "--max-samples", "1"], r"2 samples x 1 laws exceeds --max-samples 1\b"),
    ('[sweep]\nmode = "grid"\nlaws = ["full"]\n[dimensions]\nkappa = { start = 1.0, stop = 2.0, step = 1e-12 }\n',
     [], r"dimensions\.kappa: .*step = 1e-12\} gives 1e\+12 points; a range may have at most 1000000 .*larger step"),
    (TINY.format(seed=1), ["--max-samples", "0"], r"--max-samples must be a positive integer, got 0"),
], ids=["samples-1e9", "grid-1e10", "grid-cut-above-the-bound", "range-step-1e-12", "max-samples-zero"])  # fmt: skip
def test_plan_sizes_are_bounded_before_any_work(tmp_path, spec, extra, pattern):
    """S10 (> 90 s, no output), S07 (65 s then MemoryError, exit 1), S08 (MemoryError, exit 1)."""
    import time

    (tmp_path / "s.toml").write_text(spec)
    before = snapshot(tmp_path)
    start = time.monotonic()
    code, _, err = sweep("s.toml", "--out", "o", *extra, cwd=tmp_path)
    assert code == 2, err
    assert re.search(pattern, one_line(err)), err
    assert time.monotonic() - start < 30
    assert snapshot(tmp_path) == before


def test_a_grid_cut_by_samples_builds_only_its_first_points():
    from rled.studies.sweep import parse_toml, sample_plan

    spec = parse_toml(GRID_1E10).replace(samples=3)
    assert [p["gamma"] for p in sample_plan(spec)] == pytest.approx([1.0, 1.00001, 1.00002])


@pytest.fixture
def silent_server():
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted = []
    stop = threading.Event()

    def serve() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                accepted.append(server.accept()[0])  # accept, then say nothing
            except OSError:
                pass

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join(5)
    for c in accepted:
        c.close()
    server.close()


@pytest.fixture
def http_server():
    import http.server
    import threading

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


@pytest.mark.slow
@pytest.mark.parametrize("peer", ["silent_server", "http_server"])
def test_a_scheduler_address_that_is_not_dask_is_refused_in_time(tmp_path, peer, request):
    """D08/D10: formerly still running after 75-120 s."""
    import time

    address = request.getfixturevalue(peer)
    (tmp_path / "s.toml").write_text(TINY.format(seed=1))
    before = snapshot(tmp_path)
    start = time.monotonic()
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["sweep", "s.toml", "--out", "o", "--no-progress", "--scheduler", address,
                         "--scheduler-timeout", "2"])  # fmt: skip
    finally:
        os.chdir(here)
    assert code == 2, err.getvalue()
    assert re.search(rf"--scheduler {re.escape(address)}: no Dask scheduler answered within 2 s .*--scheduler-timeout",
                     one_line(err.getvalue()))  # fmt: skip
    assert time.monotonic() - start < 30
    assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_tune_refuses_a_scheduler_that_is_not_dask_in_time(tmp_path, silent_server):
    """The same class in rled tune: its --scheduler had no handshake and waited on a silent peer."""
    import time

    before = snapshot(tmp_path)
    start = time.monotonic()
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(
                ["tune", "fair-comparison-100V", "--out", "o", "--no-progress", "--scheduler", silent_server,
                 "--scheduler-timeout", "2"]
            )  # fmt: skip
    finally:
        os.chdir(here)
    assert code == 2, err.getvalue()
    assert re.search(
        rf"--scheduler {re.escape(silent_server)}: no Dask scheduler answered within 2 s .*--scheduler-timeout",
        one_line(err.getvalue()),
    )
    assert time.monotonic() - start < 30
    assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_ctrl_c_during_a_local_cluster_sweep_prints_one_line(tmp_path):
    """R18: the terminal's SIGINT reaches the whole process group; the Dask workers printed
    KeyboardInterrupt tracebacks and distributed warnings before the one line."""
    import signal
    import time

    (tmp_path / "long.toml").write_text(TINY.format(seed=3).replace("samples = 4", "samples = 60")
                                        .replace("horizon = 0.02", "horizon = 0.3").replace("batch_size = 2",
                                                                                            "batch_size = 1"))  # fmt: skip
    exe = rled_command()[0]
    proc = subprocess.Popen([exe, "sweep", "long.toml", "--out", "l", "--workers", "2", "--no-progress"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=ctrl_c_as_in_a_terminal)  # fmt: skip
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list((tmp_path / "l" / "batches").glob("batch_*.parquet")):
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the main process and every worker
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == [
        "rled sweep: interrupted; finished batches are kept in l, rerun with --resume to complete the sweep"
    ], err
    assert not list((tmp_path / "l" / "batches").glob(".*tmp*"))


@pytest.mark.slow
def test_a_sweep_whose_every_row_is_invalid_exits_2(tmp_path):
    """S42: formerly exit 0 with every row 'invalid'; the table of reasons is still written."""
    (tmp_path / "s.toml").write_text('[base]\nhorizon = 0.02\nnoise_dt = 1e-300\ncurrent_noise_std = 0.01\n[sweep]\n'
                                     'samples = 2\nlaws = ["full"]\n[dimensions]\n'
                                     'kappa = { distribution = "uniform", low = 6.0, high = 8.0 }\n')  # fmt: skip
    (tmp_path / "notes.txt").write_text("mine\n")
    before = snapshot(tmp_path)
    code, _, err = sweep("s.toml", "--out", "o", cwd=tmp_path)
    assert code == 2, err
    assert re.search(r"every sample of every law is invalid, e\.g\. sample 0: noise_dt=1e-300 must be a whole multiple "
                     r"of the step .*o/results\.parquet", one_line(err))  # fmt: skip
    assert {k: v for k, v in snapshot(tmp_path).items() if not k.startswith("o")} == before
    assert pq.read_table(tmp_path / "o" / "results.parquet").column("status").to_pylist() == ["invalid", "invalid"]


def test_an_overflowing_dimension_value_is_refused_up_front_without_a_numpy_warning(tmp_path):
    """S37: rel_J = 1e308 leaked a NumPy RuntimeWarning with its source line; the spec's number check
    (robot_models.numbers) now refuses it before anything runs, naming the value."""
    (tmp_path / "s.toml").write_text('[base]\nhorizon = 0.02\n[sweep]\nmode = "grid"\nlaws = ["full"]\n[dimensions]\n'
                                     'rel_J = [1e308, 0.1]\n')  # fmt: skip
    exe = rled_command()[0]
    proc = subprocess.run(
        [exe, "sweep", "s.toml", "--out", "o", "--workers", "0", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )  # a warning must reach the real stderr
    err = proc.stderr
    assert proc.returncode == 2, err
    assert "RuntimeWarning" not in err and "Warning" not in err, err
    assert err.strip().splitlines() == [
        "rled sweep: error: s.toml: dimensions.rel_J[0]=1e+308 is beyond 1e+150: squares and products of it "
        "overflow a double; use a realistic value"
    ], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_local_cluster_sweep_is_quiet_when_another_cluster_holds_the_dashboard_port(tmp_path):
    """Another Dask cluster (or any server) on 8787 made every LocalCluster sweep print distributed's
    'Port 8787 is already in use' UserWarning; the cluster's HTTP server now takes a free port."""
    import socket

    holder = socket.socket()
    try:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        holder.bind(("127.0.0.1", 8787))
        holder.listen(1)
    except OSError:
        pass  # already held by someone else: the condition of the test holds anyway
    try:
        (tmp_path / "s.toml").write_text(TINY.format(seed=5).replace("samples = 4", "samples = 2"))
        exe = rled_command()[0]
        proc = subprocess.run([exe, "sweep", "s.toml", "--out", "o", "--workers", "1", "--no-progress"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300)  # fmt: skip
    finally:
        holder.close()
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr


def test_the_interrupted_sync_race_of_distributed_is_dropped_and_nothing_else(caplog):
    """distributed's sync() cancel callback reads ``future`` unbound when Ctrl-C lands inside a
    blocking call; tornado logs that NameError. rled drops exactly that record, no other error."""
    import logging

    from rled.studies.sweep import runner

    runner._drop_interrupted_sync_race()
    runner._drop_interrupted_sync_race()  # installed once
    logger = logging.getLogger("tornado.application")
    assert sum(isinstance(f, runner._InterruptedSyncRace) for f in logger.filters) == 1

    def logged(exc: BaseException) -> list[str]:
        caplog.clear()
        try:
            raise exc
        except BaseException:
            logger.error("Exception in callback", exc_info=True)
        return [r.getMessage() for r in caplog.records if r.name == "tornado.application"]

    with caplog.at_level(logging.ERROR, logger="tornado.application"):
        race = NameError("cannot access free variable 'future' where it is not associated with a value")
        assert logged(race) == []
        assert logged(NameError("name 'x' is not defined")) == ["Exception in callback"]
        assert logged(RuntimeError("'future'")) == ["Exception in callback"]
