"""The CLI's divergence handling (issue 10, defect 6), with --log-dt.

Through the real ``rled`` entry point. The divergence oracle: the law that completed is written
with the same number of logged rows as a run of that law alone, and the diverged law's partial
log ends before the horizon with finite rows only.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import run_rled as _rled


@pytest.mark.slow
def test_divergence_names_the_law_and_keeps_what_completed(tmp_path):
    # Classical RK4 at dt = 0.5 ms (beyond its stability limit for L/R = 53 us): the full law still
    # tracks, the torque-level law diverges within 1 ms. (The exponential scheme is stable there.)
    common = [
        "--scheme",
        "rk4",
        "--horizon",
        "0.05",
        "--dt",
        "5e-4",
        "--log-dt",
        "1e-3",
        "--no-halving",
        "--no-progress",
    ]
    proc = _rled("reproduce", "--out", "both", "--laws", "full", "torque_level", *common, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "law 'torque_level' diverged" in line and "full" in line and "both" in line, line
    out = tmp_path / "both"
    names = {p.name for p in out.iterdir()}
    assert {
        "timeseries_full.npz",
        "timeseries_torque_level_partial.npz",
        "divergence.json",
        "rled-manifest.json",
    } <= names
    info = json.loads((out / "divergence.json").read_text())
    assert info["diverged"]["law"] == "torque_level" and info["diverged"]["completed_laws"] == ["full"]
    assert set(info["laws"]) == {"full"}
    partial = np.load(out / "timeseries_torque_level_partial.npz")
    assert partial["t"][-1] < 0.05 and np.all(np.isfinite(partial["x"]))
    alone = _rled("reproduce", "--out", "alone", "--laws", "full", *common, cwd=tmp_path)
    assert alone.returncode == 0, alone.stderr
    full, ref = np.load(out / "timeseries_full.npz"), np.load(tmp_path / "alone" / "timeseries_full.npz")
    assert full["t"].shape == ref["t"].shape and np.allclose(full["x"], ref["x"], rtol=0, atol=0)
