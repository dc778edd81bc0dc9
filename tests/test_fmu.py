"""``rled fmu``: FMI 3.0/2.0 co-simulation units checked by a real FMI client (FMPy).

Oracles: FMPy's validation of the description; ``rled simulate --sampled`` (the constant-folded
loop, and the parametric loop with ``--load-mass``/``--set``) for the closed-loop unit; the law's
CasADi function evaluated in Python, with explicit Euler on its controller state, for the
controller unit.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from support import closed_loop_deviations, fmu_unit, relative_deviation  # noqa: E402

from rled import robot_models  # noqa: E402
from rled.robot_models.spatial import model_standard_parameters  # noqa: E402
from rled.studies.cli import main  # noqa: E402
from rled.studies.jobs.fmu import describe_parameter  # noqa: E402

ROBOT = "two_link_benchmark"
TS = 1e-3
REL = 1e-12


def _rled(*argv: str) -> int:
    return main([*argv])


@pytest.fixture(scope="module")
def units(tmp_path_factory) -> dict[tuple[str, str], Path]:
    """Every unit of the full law on the benchmark, built through the rled entry point."""
    root = tmp_path_factory.mktemp("fmu")
    out = {}
    for unit in ("controller", "closed-loop"):
        for fmi in ("3", "2"):
            out[unit, fmi] = fmu_unit(ROBOT, "full", unit, fmi, root / f"{unit}-{fmi}", "--sampled", str(TS))
    return out


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> dict[str, dict[str, np.ndarray]]:
    """``rled simulate --sampled`` over 1 s: default numbers, --load-mass 30, --set R=2,1.8."""
    root = tmp_path_factory.mktemp("sim")
    runs = {"default": (), "load": ("--load-mass", "30"), "R": ("--set", "R=2.0,1.8")}
    out = {}
    for key, extra in runs.items():
        target = root / key
        assert (
            _rled(
                "simulate",
                "--robot",
                ROBOT,
                "--laws",
                "full",
                "--sampled",
                str(TS),
                "--horizon",
                "1",
                "--no-progress",
                "--out",
                str(target),
                *extra,
            )
            == 0
        )
        data = np.load(target / "timeseries_full.npz")
        out[key] = {k: data[k] for k in ("t", "x", "y")}
    return out


@pytest.mark.slow
def test_units_are_valid_fmi_and_carry_their_sources(units):
    for (unit, fmi), path in units.items():
        assert validate_fmu(str(path)) == [], (unit, fmi)
        md = read_model_description(str(path))
        assert md.fmiVersion == ("3.0" if fmi == "3" else "2.0")
        assert md.generationTool.startswith("rled ")
        assert md.variableNamingConvention == "structured"
        names = [v.name for v in md.modelVariables]
        assert len(names) == len(set(names))
        units_of = {
            v.name: v.unit if fmi == "3" else (v.declaredType.unit if v.declaredType else v.unit)
            for v in md.modelVariables
        }
        assert units_of["q[1]"] == "rad" and units_of["I[2]"] == "A" and units_of["u[1]"] == "V"
        members = zipfile.ZipFile(path).namelist()
        folder = "x86_64-linux" if fmi == "3" else "linux64"
        assert f"binaries/{folder}/{md.coSimulation.modelIdentifier}.so" in members
        assert "sources/buildDescription.xml" in members and "modelDescription.xml" in members
        fmpy.dump(str(path))  # prints; raises on a description it cannot read


def _columns(result, name: str, n: int = 2) -> np.ndarray:
    return np.stack([result[f"{name}[{i + 1}]"] for i in range(n)], axis=1)


def _compare_closed_loop(result, run: dict[str, np.ndarray], n: int = 2) -> None:
    deviations = closed_loop_deviations(result, run, n)
    assert deviations.pop("time") <= 1e-12
    for name, err in deviations.items():
        assert err <= REL, f"{name}: largest relative deviation {err:.3g} from rled simulate"


@pytest.mark.slow
@pytest.mark.parametrize("fmi", ["3", "2"])
def test_closed_loop_unit_equals_rled_simulate_sampled(units, simulated, fmi):
    result = fmpy.simulate_fmu(str(units["closed-loop", fmi]), stop_time=1.0, output_interval=TS)
    _compare_closed_loop(result, simulated["default"])


def test_closed_loop_parameters_act_as_load_mass_and_set(units, simulated):
    """plant.load_mass set through FMPy is ``--load-mass``; the body parameters (those of the bodies
    without the load, Pinocchio's at load_mass=0 by default) act as the true pi; --set R as plant.R."""
    path = str(units["closed-loop", "3"])
    from rled.controllers import Gains
    from rled.controllers.parametric import ParameterSet
    from rled.studies.jobs.fmu import parameter_values

    md = read_model_description(path)
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    bare = model_standard_parameters(robot_models.load_robot(ROBOT, load_mass=0.0).model)
    assert [start[describe_parameter("pi", k + 1)[0]] for k in range(bare.size)] == bare.tolist()
    assert start["plant.load_mass"] == 40.0  # the catalogue's load
    loaded = fmpy.simulate_fmu(path, stop_time=1.0, output_interval=TS, start_values={"plant.load_mass": 30.0})
    _compare_closed_loop(loaded, simulated["load"])
    assert (
        relative_deviation(_columns(loaded, "q"), simulated["default"]["x"][:, :2]) > 1e-3
    )  # the load changes the run
    robot = robot_models.load_robot(ROBOT, load_mass=30.0)
    pi = model_standard_parameters(robot.model)
    bodies = {describe_parameter("pi", k + 1)[0]: float(v) for k, v in enumerate(pi)}
    assert parameter_values(ParameterSet.of(robot_models.derive(robot), Gains.paper()), (("pi", pi.size),)) == bodies
    _compare_closed_loop(
        fmpy.simulate_fmu(path, stop_time=1.0, output_interval=TS, start_values={**bodies, "plant.load_mass": 0.0}),
        simulated["load"],
    )
    resistance = {"plant.R[1]": 2.0, "plant.R[2]": 1.8}
    _compare_closed_loop(
        fmpy.simulate_fmu(path, stop_time=1.0, output_interval=TS, start_values=resistance), simulated["R"]
    )


@pytest.mark.parametrize("mass", [-1.0, 200.0])
def test_closed_loop_refuses_a_load_mass_out_of_range(units, mass):
    with pytest.raises(FMICallException):
        fmpy.simulate_fmu(
            str(units["closed-loop", "2"]), stop_time=0.01, output_interval=TS, start_values={"plant.load_mass": mass}
        )


def test_closed_loop_refuses_a_non_zero_structural_zero(units):
    """The unit's plant keeps the planar arm's out-of-plane inertial parameters at zero (its
    structure, ``controllers.parametric.structural_zeros``): setting one through FMPy is an error,
    not a value silently ignored."""
    from rled.controllers.parametric import structural_zeros

    first = structural_zeros(robot_models.derive(robot_models.load_robot(ROBOT)))[0]
    name = describe_parameter("pi", first + 1)[0]
    with pytest.raises(FMICallException):
        fmpy.simulate_fmu(str(units["closed-loop", "3"]), stop_time=0.01, output_interval=TS, start_values={name: 0.01})


class _Slave:
    """FMPy's low-level co-simulation API over either version, addressed by variable name."""

    def __init__(self, path: Path):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        cls = FMU3Slave if self.md.fmiVersion.startswith("3") else FMU2Slave
        self.fmu = cls(
            guid=self.md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="test",
        )
        self.v3 = cls is FMU3Slave
        self.fmu.instantiate()
        if not self.v3:
            self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        refs, vals = [self.vr[k] for k in values], [float(v) for v in values.values()]
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(refs, vals)

    def get(self, names: list[str]) -> np.ndarray:
        refs = [self.vr[k] for k in names]
        return np.array((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(refs))


def _law_oracle(gains_changes: dict[str, float] | None = None):
    """The runtime-gains law and its default p, p0 (what the unit's parameters default to)."""
    from rled.studies.jobs.fmu import fmu_scenario
    from rled.studies.jobs.generate import runtime_gains_law

    robot = robot_models.load_robot(ROBOT)
    dyn = robot_models.derive(robot)
    scenario = fmu_scenario(robot, "full", TS, None)
    law, parameters = runtime_gains_law(dyn, "full", scenario.gains)
    values = dict(parameters.defaults)
    values.update({k: (v,) for k, v in (gains_changes or {}).items()})
    p = np.concatenate([values[name] for name, _ in parameters.step])
    p0 = np.concatenate([values[name] for name, _ in parameters.initial])
    return law, p, p0


def _inputs(k: int) -> dict[str, np.ndarray]:
    """A deterministic, varied input sequence (measurements and reference) at sample k."""
    t = k * TS
    return {
        "q": np.array([-0.5 + 0.3 * np.sin(3 * t), -1.2 + 0.2 * np.cos(2 * t)]),
        "dq": np.array([0.9 * np.cos(3 * t), -0.4 * np.sin(2 * t)]),
        "I": np.array([2.0 * np.sin(40 * t), -1.5 + np.cos(25 * t)]),
        "qd": np.array([-0.4 + 0.1 * t, -1.1]),
        "dqd": np.array([0.1, 0.0]),
        "ddqd": np.array([0.0, 0.05 * t]),
        "dddqd": np.array([0.0, 0.05]),
    }


def _named(values: dict[str, np.ndarray]) -> dict[str, float]:
    return {f"{k}[{i + 1}]": float(x) for k, v in values.items() for i, x in enumerate(v)}


@pytest.mark.parametrize("fmi", ["3", "2"])
def test_controller_unit_is_the_law_sampled(units, fmi):
    law, p, p0 = _law_oracle()
    slave = _Slave(units["controller", fmi])
    first = _inputs(0)
    slave.set(_named(first))
    slave.fmu.exitInitializationMode()
    xc = np.array(law.initial_state_fn(first["q"], first["qd"], p, p0)).ravel()
    for k in range(60):
        values = _inputs(k)
        slave.set(_named(values))
        u = slave.get(["u[1]", "u[2]"])
        out = law.step(**values, xc=xc, p=p)
        expected = np.array(out["u"]).ravel()
        np.testing.assert_allclose(u, expected, rtol=REL, atol=REL * np.max(np.abs(expected)))
        slave.fmu.doStep(k * TS, TS)
        xc = xc + TS * np.array(out["dxc"]).ravel()
    slave.fmu.terminate()
    slave.fmu.freeInstance()


def test_controller_refuses_another_step_and_nan_keeps_state(units):
    law, p, p0 = _law_oracle()
    slave = _Slave(units["controller", "3"])
    slave.set(_named(_inputs(0)))
    slave.fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        slave.fmu.doStep(0.0, 2 * TS)  # not the sample period
    slave.fmu.doStep(0.0, TS)
    bad = _named(_inputs(1))
    bad["I[2]"] = float("nan")
    slave.set(bad)
    with pytest.raises(FMICallException):
        slave.fmu.doStep(TS, TS)
    # the refused sample left the controller state as it was: the next samples are the oracle's
    xc = np.array(law.initial_state_fn(_inputs(0)["q"], _inputs(0)["qd"], p, p0)).ravel()
    xc = xc + TS * np.array(law.step(**_inputs(0), xc=xc, p=p)["dxc"]).ravel()
    for k in (1, 2):
        slave.set(_named(_inputs(k)))
        out = law.step(**_inputs(k), xc=xc, p=p)
        expected = np.array(out["u"]).ravel()
        np.testing.assert_allclose(slave.get(["u[1]", "u[2]"]), expected, rtol=REL, atol=REL * np.max(np.abs(expected)))
        slave.fmu.doStep(k * TS, TS)
        xc = xc + TS * np.array(out["dxc"]).ravel()


def test_controller_gains_are_tunable(units):
    law, p, p0 = _law_oracle({"kappa": 9.0})
    slave = _Slave(units["controller", "3"])
    slave.set(_named(_inputs(0)))
    slave.fmu.exitInitializationMode()
    slave.set({"gains.kappa": 9.0})  # tunable: set in step mode
    out = law.step(
        **_inputs(0), xc=np.array(law.initial_state_fn(_inputs(0)["q"], _inputs(0)["qd"], p, p0)).ravel(), p=p
    )
    expected = np.array(out["u"]).ravel()
    np.testing.assert_allclose(slave.get(["u[1]", "u[2]"]), expected, rtol=REL, atol=REL * np.max(np.abs(expected)))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--law", "no_such_law", "--sampled", "1e-3"], "unknown law"),
        (["--law", "full", "--sampled", "1e-3", "--fmi", "4"], "--fmi 4"),
        (["--law", "full"], "--sampled"),
        (["--law", "full", "--sampled", "1e-3", "--unit", "closed-loop", "--real", "float"], "--real float"),
        (["--law", "full", "--unit", "closed-loop", "--reference", "builtin"], "--reference"),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert _rled("fmu", "--robot", ROBOT, "--out", str(out), *argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_refuses_a_directory_rled_does_not_own(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    assert _rled("fmu", "--robot", ROBOT, "--law", "full", "--sampled", "1e-3", "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not created by rled" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_casadi_daebuilder_does_not_import_co_simulation_units(units, tmp_path):
    """CasADi 3.8's FMU import reads model-exchange units only; recorded so a release that
    imports co-simulation units is noticed (then test the units through it)."""
    casadi = pytest.importorskip("casadi")
    for fmi in ("3", "2"):
        folder = tmp_path / fmi
        zipfile.ZipFile(units["closed-loop", fmi]).extractall(folder)
        with pytest.raises(RuntimeError, match="ModelExchange|dependencies"):
            casadi.DaeBuilder("unit", str(folder))


@pytest.mark.slow
@pytest.mark.parametrize(
    "extra, simulate_extra",
    [
        ((), ()),  # continuous mode: exponential scheme, step-ahead sign (the folded loop)
        (("--epsilon", "0.05"), ("--epsilon", "0.05", "--load-mass", "40")),  # adaptive scheme (the parametric loop)
    ],
    ids=["continuous", "adaptive"],
)
def test_closed_loop_unit_equals_rled_simulate_continuous(tmp_path, extra, simulate_extra):
    """Without --sampled the unit runs the scenario's continuous scheme; the adaptive scheme's
    substep and W matrix carry across communication steps as across the simulator's chunks.
    (The adaptive run is compared with the parametric loop, --load-mass at the robot's default:
    the folded loop's roundoff differs, which the step control turns into other substeps.)"""
    assert (
        _rled("fmu", "--robot", ROBOT, "--law", "full", "--unit", "closed-loop", "--out", str(tmp_path / "u"), *extra)
        == 0
    )
    assert (
        _rled(
            "simulate",
            "--robot",
            ROBOT,
            "--laws",
            "full",
            "--horizon",
            "1",
            "--no-progress",
            "--out",
            str(tmp_path / "s"),
            *simulate_extra,
        )
        == 0
    )
    data = np.load(tmp_path / "s" / "timeseries_full.npz")
    (path,) = (tmp_path / "u").glob("*.fmu")
    result = fmpy.simulate_fmu(str(path), stop_time=1.0, output_interval=1e-3)
    _compare_closed_loop(result, {k: data[k] for k in ("t", "x", "y")})


@pytest.mark.slow
def test_float_controller_unit_tracks_the_double_law(tmp_path):
    """--real float: the same law in single precision, within float rounding of the double law."""
    assert (
        _rled(
            "fmu",
            "--robot",
            ROBOT,
            "--law",
            "full",
            "--sampled",
            str(TS),
            "--real",
            "float",
            "--out",
            str(tmp_path / "f"),
        )
        == 0
    )
    (path,) = (tmp_path / "f").glob("*.fmu")
    assert validate_fmu(str(path)) == []
    law, p, p0 = _law_oracle()
    slave = _Slave(path)
    slave.set(_named(_inputs(0)))
    slave.fmu.exitInitializationMode()
    xc = np.array(law.initial_state_fn(_inputs(0)["q"], _inputs(0)["qd"], p, p0)).ravel()
    for k in range(20):
        slave.set(_named(_inputs(k)))
        out = law.step(**_inputs(k), xc=xc, p=p)
        expected = np.array(out["u"]).ravel()
        np.testing.assert_allclose(
            slave.get(["u[1]", "u[2]"]), expected, rtol=1e-4, atol=1e-4 * np.max(np.abs(expected))
        )
        slave.fmu.doStep(k * TS, TS)
        xc = xc + TS * np.array(out["dxc"]).ravel()


@pytest.mark.slow
def test_builtin_reference_controller_is_the_law_on_the_scenario_reference(tmp_path):
    """--reference builtin: the reference generator inside the unit is the scenario's reference."""
    from rled.studies.jobs.fmu import fmu_scenario

    assert (
        _rled(
            "fmu",
            "--robot",
            ROBOT,
            "--law",
            "full",
            "--sampled",
            str(TS),
            "--reference",
            "builtin",
            "--out",
            str(tmp_path / "b"),
        )
        == 0
    )
    (path,) = (tmp_path / "b").glob("*.fmu")
    assert validate_fmu(str(path)) == []
    reference = fmu_scenario(robot_models.load_robot(ROBOT), "full", TS, None).build_reference(2)
    law, p, p0 = _law_oracle()
    slave = _Slave(path)
    assert "qd[1]" not in [v.name for v in slave.md.modelVariables if v.causality == "input"]
    measured = {k: v for k, v in _inputs(0).items() if k in ("q", "dq", "I")}
    slave.set(_named(measured))
    slave.fmu.exitInitializationMode()
    qd0 = reference(0.0)[0]
    xc = np.array(law.initial_state_fn(measured["q"], qd0, p, p0)).ravel()
    for k in range(30):
        measured = {key: v for key, v in _inputs(k).items() if key in ("q", "dq", "I")}
        slave.set(_named(measured))
        qd, dqd, ddqd, dddqd = reference(k * TS)
        out = law.step(**measured, qd=qd, dqd=dqd, ddqd=ddqd, dddqd=dddqd, xc=xc, p=p)
        expected = np.array(out["u"]).ravel()
        np.testing.assert_allclose(slave.get(["u[1]", "u[2]"]), expected, rtol=REL, atol=REL * np.max(np.abs(expected)))
        np.testing.assert_allclose(slave.get(["qd[1]", "qd[2]"]), qd, rtol=REL)
        slave.fmu.doStep(k * TS, TS)
        xc = xc + TS * np.array(out["dxc"]).ravel()


@pytest.mark.slow
@pytest.mark.parametrize("unit, fmi", [("controller", "3"), ("closed-loop", "2")])
def test_units_build_from_their_sources(units, tmp_path, unit, fmi):
    """An importer on another platform builds the unit from sources/ (FMI 3: buildDescription.xml,
    FMI 2: SourceFiles): FMPy's own build (cmake) compiles it and the result runs like ours."""
    import shutil

    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed (FMPy builds sources with it)")
    from fmpy.build import build_platform_binary

    folder = tmp_path / "unit"
    zipfile.ZipFile(units[unit, fmi]).extractall(folder)
    shutil.rmtree(folder / "binaries")
    build_platform_binary(folder)
    name = "u[1]" if unit == "controller" else "q[1]"
    ours = fmpy.simulate_fmu(str(units[unit, fmi]), stop_time=0.05, output_interval=TS)
    theirs = fmpy.simulate_fmu(str(folder), stop_time=0.05, output_interval=TS)
    np.testing.assert_allclose(theirs[name], ours[name], rtol=1e-9, atol=1e-12)


def test_closed_loop_core_sizes_the_driver_arrays_from_the_driver():
    """The driver's tol and adapt lengths are defined once, in the driver (RLED_SIM_TOL_LEN,
    RLED_SIM_ADAPT_LEN): the driver indexes neither beyond them (its pointer arguments into adapt
    included), and the closed-loop unit's core takes its sizes and start values from them."""
    import re

    from rled.codegen import simulator

    driver = simulator.TEMPLATE.read_text()
    assert f"#define RLED_SIM_TOL_LEN {simulator.TOL_LEN}\n" in driver
    assert f"#define RLED_SIM_ADAPT_LEN {simulator.ADAPT_LEN}\n" in driver

    def highest(name: str) -> int:
        return max(int(k) for k in re.findall(rf"\b{name}\[(\d+)\]", driver))

    # rled_sim_ros_attempt(..., &adapt[6], &adapt[8]) reads fx_valid[0] and h_lu[0..1]
    assert "&adapt[6], &adapt[8]" in driver and "h_lu + 1" in driver and "h_lu + 2" not in driver
    assert highest("tol") < simulator.TOL_LEN
    assert max(highest("adapt"), 8 + 1) < simulator.ADAPT_LEN
    assert len(simulator.ADAPT_START) == simulator.ADAPT_LEN
    core = (Path(simulator.__file__).parent / "templates" / "fmu_closed_loop_core.c.in").read_text()
    assert re.findall(r"\b(?:tol|adapt)\[\d+\]", core) == []  # no hand-written size or slot
    assert "double tol[RLED_FMU_TOL_LEN];" in core and "double adapt[RLED_FMU_ADAPT_LEN];" in core


def test_closed_loop_unit_carries_the_driver_sizes(units):
    from rled.codegen import simulator

    with zipfile.ZipFile(units["closed-loop", "3"]) as z:
        (name,) = [m for m in z.namelist() if m.endswith("rled_fmu_core.c")]
        core = z.read(name).decode()
    assert f"#define RLED_FMU_TOL_LEN {simulator.TOL_LEN} " in core
    assert f"#define RLED_FMU_ADAPT_LEN {simulator.ADAPT_LEN} " in core
    assert f"#define RLED_FMU_ABI {simulator.ABI_VERSION} " in core
    start = ", ".join(repr(v) for v in simulator.ADAPT_START)
    assert f"rled_fmu_adapt_start[RLED_FMU_ADAPT_LEN] = {{{start}}};" in core
