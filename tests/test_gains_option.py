"""``--gains FILE`` on codegen, pil and fmu: the file's values reach what the command builds.

The oracles are independent routes to the same gains: the library call with a ``Gains`` built by
hand (codegen), and FMPy's reading of the unit's modelDescription.xml (fmu).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import run_rled

from rled.controllers import Gains
from rled.studies.jobs.generate import generate_law

ROBOT = "two_link_benchmark"
GAINS_TOML = "kappa = 5.0\nGamma = [9.0, 12.0]\n"


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.suffix in (".c", ".h")}


@pytest.mark.slow
def test_codegen_gains_file_equals_the_library_call_with_those_gains(tmp_path, private_cache):
    (tmp_path / "g.toml").write_text(GAINS_TOML)
    proc = run_rled("codegen", "--robot", ROBOT, "--law", "full", "--out", "cli", "--gains", "g.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    by_hand = Gains.paper().replace(kappa=5.0, Gamma=np.array([9.0, 12.0]))
    generate_law(ROBOT, "full", tmp_path / "api", gains=by_hand)
    generate_law(ROBOT, "full", tmp_path / "paper", gains=Gains.paper())
    cli, api, paper = (_files(tmp_path / d) for d in ("cli", "api", "paper"))
    assert cli == api
    assert cli != paper  # the file's gains are folded in, not the defaults


@pytest.mark.slow
def test_a_bad_gains_file_is_refused_before_any_build(tmp_path, private_cache):
    (tmp_path / "bad.toml").write_text("kapa = 5.0\n")
    for args in (
        ["codegen", "--robot", ROBOT, "--law", "full", "--out", "out"],
        ["pil", "--robot", ROBOT, "--law", "full", "--out", "out", "--horizon", "0.01"],
        ["fmu", "--robot", ROBOT, "--law", "full", "--out", "out", "--sampled", "1e-3"],
    ):
        proc = run_rled(*args, "--gains", "bad.toml", cwd=tmp_path)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "kapa" in lines[0] and "bad.toml" in lines[0], (args, proc.stderr)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"], args  # not even a cache entry


@pytest.mark.slow
def test_fmu_gains_file_sets_the_units_parameter_start_values(tmp_path, private_cache):
    fmpy = pytest.importorskip("fmpy")
    (tmp_path / "g.toml").write_text(GAINS_TOML)
    proc = run_rled(
        "fmu",
        "--robot",
        ROBOT,
        "--law",
        "full",
        "--out",
        "unit",
        "--sampled",
        "1e-3",
        "--gains",
        "g.toml",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    [path] = (tmp_path / "unit").glob("*.fmu")
    starts = {v.name: v.start for v in fmpy.read_model_description(str(path)).modelVariables}
    assert float(starts["gains.kappa"]) == 5.0
    assert [float(starts["gains.Gamma[1]"]), float(starts["gains.Gamma[2]"])] == [9.0, 12.0]
    assert float(starts["gains.sigma"]) == Gains.paper().sigma  # keys left out keep the defaults
