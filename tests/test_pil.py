"""``rled pil`` through the real entry point on a short horizon.

Oracles: the host's own sampled-mode simulation with the double controller (``rled simulate
--sampled``, the compiled simulator), and the host build of the same float C closing the same
loop; the emulated image must coincide with the latter (bit-for-bit steps) and track the former
within float rounding.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing: .ci/run installs it"
)


@pytest.mark.slow
def test_rled_pil_short_run_matches_host_float_and_double(tmp_path, monkeypatch):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    out = tmp_path / "pil"
    proc = subprocess.run(
        [
            exe,
            "pil",
            "--robot",
            "two_link_benchmark",
            "--law",
            "torque_level",
            "--target",
            "cortex-m4f",
            "--sampled",
            "1e-3",
            "--horizon",
            "0.05",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["laws"]) == {"pil", "host_float", "host_double"}
    diffs = metrics["window_metric_differences_deg"]
    # the host build of the same float C computes the same bits (no libm trig), so the two loops coincide
    assert diffs["pil-host_float"] == 0.0 and diffs["pil-host_double"] < 1e-2, diffs
    ins = metrics["instructions_per_step"]
    assert ins["steps"] == 51 and 0 < ins["min"] <= ins["median"] <= ins["max"]
    assert 0 < metrics["cpu_load"]["median"] < 1
    for name in ("report.md", "tracking_errors.png", "instructions_histogram.png"):
        assert (out / name).is_file(), name
    assert "pil-host_float" in proc.stdout
