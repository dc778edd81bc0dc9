"""One parameter schema: the dataclasses, the parametric layout, --set, the sweep and the gains
file all name the numbers of ``controllers.parameter_schema.PARAMETERS`` and nothing else."""

from __future__ import annotations

import dataclasses

import pytest

from rled.controllers import Gains, parameter_schema
from rled.controllers.imperfections import layout_entries
from rled.controllers.parameter_schema import Group, Size, names, parameter
from rled.controllers.parametric import ParameterSet, parameter_layout
from rled.robot_models import ACTUATOR_FIELDS, Actuators
from rled.studies.cli.reproduce_cmd import RUN_TIME_NAMES, _parameters
from rled.studies.sweep.spec import GAIN_DIMENSIONS


def test_the_dataclasses_hold_the_schema_fields():
    assert tuple(f.name for f in dataclasses.fields(Gains)) == names(Group.GAIN)
    assert tuple(parameter(n).motor_field for n in names(Group.TRUE)) == ACTUATOR_FIELDS
    assert {f.name for f in dataclasses.fields(Actuators)} >= set(ACTUATOR_FIELDS)
    assert {parameter(n).motor_field for n in names(Group.NOMINAL)} <= set(ACTUATOR_FIELDS)


def test_the_parametric_layout_is_the_schema_in_order(two_link_dynamics):
    n, m = two_link_dynamics.n, two_link_dynamics.regressor.m
    layout = parameter_layout(n, m, 20, epsilon=True, imperfections=True)
    carried = [p for p in parameter_schema.PARAMETERS if p.carried]
    assert [name for name, _ in layout.entries] == [p.name for p in carried]
    assert dict(layout.entries)["Gamma"] == n and dict(layout.entries)["eta"] == 3 and dict(layout.entries)["pi"] == 20
    without = parameter_layout(n, m, 20, epsilon=False)
    assert "epsilon" not in dict(without.entries) and "voltage_limit" not in dict(without.entries)
    assert [name for name, _ in layout_entries(n)] == list(names(Group.IMPERFECTION))


def test_a_parameter_set_gives_every_carried_value(two_link_dynamics):
    values = ParameterSet.of(two_link_dynamics, Gains.paper(epsilon=50.0)).values()
    expected = [p.name for p in parameter_schema.PARAMETERS if p.group != Group.IMPERFECTION]
    assert list(values) == expected
    assert values["R0"] is not None and float(values["kappa"]) == 8.0 and float(values["epsilon"]) == 50.0


def test_set_and_sweep_and_gains_file_derive_from_the_schema():
    assert RUN_TIME_NAMES == names(settable=True)
    assert "epsilon" not in RUN_TIME_NAMES and "pi" not in RUN_TIME_NAMES  # --epsilon, --load-mass
    assert set(GAIN_DIMENSIONS) == {"kappa", "gamma", "Gamma", "sigma", "epsilon"}
    scalars = {n for n in RUN_TIME_NAMES if parameter(n).size == Size.ONE}
    assert scalars == {"kappa", "gamma", "sigma"}


def test_set_parses_by_the_schema_sizes():
    class Args:
        load_mass = None
        parameters = ["kappa=4", "Gamma=10,12", "R0=1.1,1.2"]

    assert _parameters(Args()) == {"kappa": 4.0, "Gamma": [10.0, 12.0], "R0": [1.1, 1.2]}
    Args.parameters = ["kappa=4,5"]
    with pytest.raises(ValueError, match="kappa is one number"):
        _parameters(Args())
    Args.parameters = ["pi=1"]
    with pytest.raises(ValueError, match="NAME one of kappa"):
        _parameters(Args())


def test_unknown_names_and_roles_are_refused():
    with pytest.raises(ValueError, match="no parameter 'kapa'"):
        parameter("kapa")
    with pytest.raises(ValueError, match="no parameter role 'tunable'"):
        names(tunable=True)


def test_the_loop_with_run_time_numbers_is_built_on_the_dataclasses_themselves():
    """No stand-in classes: the run-time loop reads ``Gains`` and ``Actuators`` whose fields are
    the symbols of p, named by the schema; a missing or unknown field is refused by name."""
    import casadi as ca

    sym = {name: ca.SX.sym(name, 2) for name in names(Group.GAIN)}
    gains = Gains.symbolic(**{k: v for k, v in sym.items() if k != "epsilon"})
    assert isinstance(gains, Gains) and gains.epsilon is None and gains.kappa is sym["kappa"]
    gains.check_sizes(2, 1)  # Gamma has 2 entries and alpha_hat0 2 = n*m
    with pytest.raises(ValueError, match="Gamma has 2 entries but the robot has 3"):
        gains.check_sizes(3, 1)
    with pytest.raises(ValueError, match=r"missing \[.sigma.\]"):
        Gains.symbolic(**{k: v for k, v in sym.items() if k not in ("sigma", "epsilon")})
    motors = Actuators.symbolic(L=ca.SX.sym("L", 3), R=ca.SX.sym("R", 3), Ke=ca.SX.sym("Ke", 3))
    assert isinstance(motors, Actuators) and motors.n == 3 and motors.KN is None
    with pytest.raises(ValueError, match=r"Actuators.symbolic takes the fields .*unknown \[.Inductance.\]"):
        Actuators.symbolic(R=ca.SX.sym("R", 3), Inductance=ca.SX.sym("L", 3))
