"""One rule for numbers (``rled.robot_models.numbers``), applied the same way by every owner.

The oracle is the rule itself, written out here as a table: a boolean, a string, None, NaN, an
infinity or an absurd magnitude is refused with the field's name, wherever the number enters
(gains, motors, parameter sets, imperfections, the sweep spec, the scenario, the C API's stub plant).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from rled.codegen.capi import StubPlant
from rled.controllers import Gains
from rled.controllers.imperfections import Imperfections
from rled.controllers.parametric import ParameterSet
from rled.robot_models import Actuators
from rled.robot_models.numbers import MAX_MAGNITUDE, real_scalar, real_vector, whole_number
from rled.studies.scenario.model import Scenario
from rled.studies.sweep import SpecError
from rled.studies.sweep.spec import parse_spec

MOTORS = {"L": [2e-4] * 2, "R": [0.5] * 2, "Ke": [10.0] * 2, "KN": [10.0] * 2, "J": [1.0] * 2}
ACT = Actuators(**MOTORS)


def _parameter_set(**changes: object) -> ParameterSet:
    fields: dict[str, object] = {
        "gains": Gains.default(2),
        "nominal": ACT,
        "actuators": ACT,
        "inertial": np.ones(20),
        "alpha_hat0": np.ones(12),
        **changes,
    }
    return ParameterSet(**fields)  # type: ignore[arg-type]  # the wrong type on purpose: the refusal is tested


# (label the message starts with, a call that puts the value v where the owner reads a number)
OWNERS = [
    ("Gains.kappa", lambda v: Gains.paper().replace(kappa=v)),
    ("Gains.epsilon", lambda v: Gains.paper().replace(epsilon=v)),
    ("Gains.Gamma", lambda v: Gains.paper().replace(Gamma=[15.0, v])),
    ("Gains.eta", lambda v: Gains.paper().replace(eta=[1e-11, v, 1e-6])),
    ("Actuators.R", lambda v: Actuators(**{**MOTORS, "R": [0.5, v]})),
    ("Actuators.L", lambda v: Actuators(**{**MOTORS, "L": [v, 2e-4]})),
    ("ParameterSet.alpha_hat0", lambda v: _parameter_set(alpha_hat0=[1.0] * 11 + [v])),
    ("ParameterSet.inertial", lambda v: _parameter_set(inertial=[1.0] * 19 + [v])),
    ("voltage_limit=", lambda v: Imperfections(voltage_limit=[24.0, v])),
    ("current_limit=", lambda v: Imperfections(current_limit=v)),
    ("current_noise_std", lambda v: Imperfections(current_noise_std=v)),
    ("noise_dt", lambda v: Imperfections(noise_dt=v)),
    ("dimensions.kappa[1]", lambda v: parse_spec({"dimensions": {"kappa": [8.0, v]}})),
    (
        "dimensions.load_mass.high",
        lambda v: parse_spec({"dimensions": {"load_mass": {"distribution": "uniform", "low": 0.0, "high": v}}}),
    ),
    ("base.horizon", lambda v: parse_spec({"base": {"horizon": v}})),
    ("StubPlant.R", lambda v: StubPlant(R=(1.0, v))),
    ("StubPlant.q0", lambda v: StubPlant(q0=v)),
]

NONE_MEANS_UNSET = ("Gains.epsilon", "current_limit=")

BAD = [
    (True, r"must be a number, got True \(bool\)"),
    (np.bool_(False), r"must be a number, got (np\.)?(bool_|False)"),
    ("8", r"must be a number, got '8' \(str\)"),
    (None, r"must be a number, got None"),
    (math.nan, r"finite, got .*nan"),
    (math.inf, r"finite, got .*inf"),
    (-math.inf, r"finite, got .*-inf"),
    (1e308, r"=1e\+308 is beyond"),
    (1j, r"must be a number, got 1j \(complex\)"),
]


@pytest.mark.parametrize("value, pattern", BAD, ids=[repr(v) for v, _ in BAD])
@pytest.mark.parametrize("label, call", OWNERS, ids=[label for label, _ in OWNERS])
def test_every_owner_refuses_the_same_bad_numbers(label, call, value, pattern):
    if value is None and label in NONE_MEANS_UNSET:
        call(value)  # None is the documented "unset" of these fields (the sgn law, no current limit)
        return
    with pytest.raises(ValueError, match=re.escape(label) + ".*" + pattern):
        call(value)


@pytest.mark.parametrize("label, call", OWNERS, ids=[label for label, _ in OWNERS])
def test_every_owner_takes_ordinary_numbers(label, call):
    """The oracle for the table above: the same call with a good number (Python or NumPy) passes."""
    for good in (2.0, 3, np.float64(2.5), np.int64(4)):
        call(good)


def test_the_sweep_refuses_with_its_own_error_type():
    with pytest.raises(SpecError, match=r"dimensions\.kappa\[0\] must be a number, got True"):
        parse_spec({"dimensions": {"kappa": [True]}})


def test_the_scenario_refuses_booleans_strings_and_non_finite_steps():
    for value, pattern in BAD[:7]:
        with pytest.raises(ValueError, match=r"Scenario\.horizon.*" + pattern):
            Scenario(horizon=value)  # type: ignore[arg-type]  # the wrong type on purpose: the refusal is tested
    with pytest.raises(ValueError, match=r"Scenario\.log_dt must be a number, got '1e-3'"):
        Scenario(log_dt="1e-3")  # type: ignore[arg-type]  # the wrong type on purpose: the refusal is tested


# (label, call with a whole number v)
COUNTS = [
    ("encoder_counts=", lambda v: Imperfections(encoder_counts=v)),
    ("noise_seed", lambda v: Imperfections(noise_seed=v)),
    ("sweep.samples", lambda v: parse_spec({"sweep": {"samples": v}})),
    ("sweep.seed", lambda v: parse_spec({"sweep": {"seed": v}})),
    ("base.encoder_counts", lambda v: parse_spec({"base": {"encoder_counts": v}})),
    ("StubPlant.substeps", lambda v: StubPlant(substeps=v)),
]


@pytest.mark.parametrize("value", [True, "8", 10.5, -1, math.nan, [3]], ids=repr)
@pytest.mark.parametrize("label, call", COUNTS, ids=[label for label, _ in COUNTS])
def test_every_count_refuses_booleans_strings_and_fractions(label, call, value):
    with pytest.raises(ValueError, match=re.escape(label) + r".*must be a whole number"):
        call(value)


def test_wrong_sizes_are_refused_naming_the_field_and_the_count():
    with pytest.raises(ValueError, match=r"Gains\.eta must have 3 entries, got 2"):
        Gains.paper().replace(eta=[1e-11, 1e-6])
    with pytest.raises(ValueError, match=r"Gains\.delta_hat0 must have 3 entries, got 4"):
        Gains.paper().replace(delta_hat0=[1.0] * 4)
    with pytest.raises(ValueError, match=r"Gains\.Gamma has 3 entries but the robot has 2 joints"):
        Gains.paper().replace(Gamma=[15.0] * 3).check_sizes(2, 6)
    with pytest.raises(ValueError, match=r"Actuators\.J has 3 values .* the other fields have 2"):
        Actuators(**{**MOTORS, "J": [1.0] * 3})
    with pytest.raises(ValueError, match=r"Actuators\.KN .* is empty"):
        Actuators(**{**MOTORS, "KN": []})
    with pytest.raises(ValueError, match=r"ParameterSet: nominal motors have 2 joints.*Gains\.Gamma 3"):
        _parameter_set(gains=Gains.paper().replace(Gamma=[15.0] * 3))
    with pytest.raises(ValueError, match=r"voltage_limit=\[24\.0, 24\.0, 24\.0\] has 3 values; the robot has 2"):
        Imperfections(voltage_limit=(24.0, 24.0, 24.0)).values(2)


# --- the functions themselves --------------------------------------------------------------------


def test_real_scalar_and_vector_return_plain_floats_and_read_only_arrays():
    assert real_scalar("x", np.float32(0.5)) == 0.5 and type(real_scalar("x", 3)) is float
    v = real_vector("v", [1, 2.5, np.int64(3)], 3, positive=True)
    assert v.dtype == float and v.tolist() == [1.0, 2.5, 3.0] and not v.flags.writeable
    assert real_vector("v", 2.0).tolist() == [2.0]  # a number is a vector of one entry
    assert real_vector("v", np.ones((2, 2))).shape == (4,)  # any shape, flattened
    assert real_scalar("x", math.inf, finite=False) == math.inf
    assert real_scalar("x", 1e300, limit=None) == 1e300
    assert real_scalar("x", -MAX_MAGNITUDE) == -MAX_MAGNITUDE


@pytest.mark.parametrize(
    "call, pattern",
    [
        (lambda: real_scalar("x", [1.0]), r"x must be a single number, got \[1\.0\]"),
        (lambda: real_scalar("x", 0.0, positive=True), r"x must be positive and finite, got 0\.0"),
        (lambda: real_scalar("x", -1.0, nonnegative=True), r"x must be non-negative and finite, got -1\.0"),
        (lambda: real_scalar("x", math.nan, finite=False), r"x must be a number, got nan"),
        (lambda: real_scalar("x", 10**400), r"x must be a number that fits a double"),
        (lambda: real_scalar("x", 2e150), r"x=2e\+150 is beyond 1e\+150"),
        (lambda: real_scalar("x", 5.0, limit=1.0, why="too big"), r"x=5 is beyond 1: too big"),
        (lambda: real_scalar("x", b"8"), r"x must be a number, got b'8' \(bytes\)"),
        (lambda: real_vector("v", []), r"v is empty; give at least one value"),
        (lambda: real_vector("v", [1.0, 2.0], 3), r"v must have 3 entries, got 2: \[1\.0, 2\.0\]"),
        (lambda: real_vector("v", [1.0, -2.0, 0.0], positive=True), r"got \[1\.0, -2\.0, 0\.0\] \(index \[1, 2\]\)"),
        (lambda: real_vector("v", [[1.0], [2.0, 3.0]]), r"v must be a number, got \[1\.0\] \(list\)"),
        (lambda: real_vector("v", [[1.0, 2.0]], flat=True), r"v must be a number or a flat list of numbers"),
        (lambda: real_vector("v", np.array([True, False])), r"v must be a number, got (np\.)?(True|bool)"),
        (lambda: real_vector("v", [1.0, "x"], fix="see the docs"), r"got 'x' \(str\) in \[1\.0, 'x'\]; see the docs"),
        (lambda: whole_number("k", 2**53, maximum=2**53 - 1), r"k must be a whole number in \[0, 9007199254740991\]"),
        (lambda: whole_number("k", 3.0, integral_floats=False), r"k must be a whole number >= 0, got 3\.0"),
        (lambda: whole_number("k", 0, minimum=1), r"k must be a whole number >= 1, got 0"),
    ],
)
def test_the_rule_and_its_messages(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()


def test_whole_numbers_take_integral_floats_unless_told_not_to():
    assert whole_number("k", 4096.0, minimum=1) == 4096 and type(whole_number("k", np.int32(7))) is int


def test_an_error_type_is_the_callers():
    with pytest.raises(SpecError, match="k must be a number"):
        real_scalar("k", "1", error=SpecError)
