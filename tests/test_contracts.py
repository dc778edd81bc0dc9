"""Contracts written once: every ``__all__`` names what its module defines, and no module
decides by comparing strings against a law or robot name outside the registries."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest
from support import rled_modules

from rled import controllers, robot_models

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("robot_models", "controllers", "codegen", "studies")


def _modules() -> list[str]:
    """Every module of the installed ``rled`` package, sub-packages included."""
    return sorted(name for name in rled_modules() if not name.endswith("__main__"))


@pytest.mark.slow
def test_every_name_in_every_all_exists():
    checked, problems = [], []
    for module_name in _modules():
        module = importlib.import_module(module_name)
        exported = getattr(module, "__all__", None)
        if exported is None:
            continue
        checked.append(module_name)
        missing = [name for name in exported if not hasattr(module, name)]
        if missing:
            problems.append(f"{module_name}.__all__ names {missing}, which the module does not define")
        if len(set(exported)) != len(exported):
            problems.append(f"{module_name}.__all__ repeats names")
        namespace: dict[str, object] = {}
        try:
            exec(f"from {module_name} import *", namespace)
        except Exception as exc:
            problems.append(f"from {module_name} import * fails: {exc!r}")
    assert {"rled.controllers", "rled.controllers.certification", "rled.robot_models", "rled.codegen"} <= set(
        checked
    ), checked
    assert not problems, "\n".join(problems)


def _comparison_patterns(names: list[str]) -> list[re.Pattern]:
    """A string literal holding ``name`` (or starting with it) compared with ==, !=, in, or startswith."""
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    literal = rf"""(['"])(?:{alternatives})\w*\1"""
    return [
        re.compile(rf"(?:==|!=)\s*{literal}"),  # x == "full"
        re.compile(rf"{literal}\s*(?:==|!=|\bin\b|\bnot\s+in\b)"),  # "full" == x, "full" in laws
        re.compile(rf"^(?!\s*for\b).*\bin\s*[\(\[\{{][^\)\]\}}]*{literal}"),  # x in ("full", ...), not a for loop
        re.compile(rf"startswith\(\s*\(?\s*{literal}"),  # x.startswith("torque_level")
    ]


def _hits(text: str, patterns: list[re.Pattern]) -> list[str]:
    return [line.strip() for line in text.splitlines() if any(p.search(line) for p in patterns)]


def test_the_name_check_catches_comparisons():
    """The scan below can fail: it flags each form of comparison it looks for, and no lookup."""
    patterns = _comparison_patterns(["full", "torque_level", "two_link_benchmark"])
    flagged = [
        'if name == "full":',
        "if robot.name != 'two_link_benchmark':",
        'if "full" in laws and baselines:',
        'smooth = law.name.startswith("torque_level")',
        'ok = kind in ("simplified", "full")',
        'law = "full" if "full" in scenario.laws else scenario.laws[0]',
    ]
    for line in flagged:
        assert _hits(line, patterns), line
    for line in [
        'for law in ("full", "simplified"):',
        'LAWS["full"]',
        'build(LAWS["torque_level" + suffix])',
        'x = {"two_link_benchmark": f}',
    ]:
        assert not _hits(line, patterns), line


def _registered_names() -> list[str]:
    """Every name a registry or enum owns: laws, robots, schemes, modes, switchings, reference kinds."""
    from rled.codegen import Scheme, Switching
    from rled.controllers import Mode, ReferenceKind

    enums = [m.value for kind in (Scheme, Mode, Switching, ReferenceKind) for m in kind]
    return list(controllers.law_names()) + robot_models.list_robots() + enums


def test_no_comparison_against_registered_names_outside_the_registries():
    patterns = _comparison_patterns(_registered_names())
    found = []
    for folder in (*PACKAGES, "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for line in _hits(path.read_text(encoding="utf-8"), patterns):
                found.append(f"{path.relative_to(ROOT)}: {line}")
    assert not found, "decide by the registries' properties or enum members, not by names:\n" + "\n".join(found)


def test_a_factory_error_is_not_reported_as_a_bad_override(monkeypatch):
    """Only the override names are checked against the factory; its own errors pass unchanged."""
    from rled.robot_models import catalogue

    def broken(load_mass: float = 1.0):
        raise TypeError("inner defect of the factory")

    monkeypatch.setitem(catalogue._CATALOGUE, "broken_arm", broken)
    with pytest.raises(TypeError, match="inner defect"):
        robot_models.load_robot("broken_arm")
    with pytest.raises(ValueError, match=r"valid overrides are \['load_mass'\]"):
        robot_models.load_robot("broken_arm", payload=3.0)


def test_velocity_like_inputs_share_names(derived_robot):
    _, dyn = derived_robot("two_link_benchmark")
    assert dyn.D_dot.name_in() == dyn.B.name_in() == ["q", "v"]
    assert dyn.regressor.Phi_dot.name_in() == ["q", "dq", "v", "a", "jerk"]
    assert dyn.regressor.Phi_a_dot.name_in() == dyn.regressor.Phi_dot.name_in()


@pytest.mark.slow
def test_the_cli_resolves_a_robot_once(monkeypatch, tmp_path):
    """``rled simulate --epsilon`` loads and derives its robot once and passes the Dynamics down."""
    from rled.studies.cli import main

    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    calls = {"load_robot": 0, "derive": 0}
    for name in calls:
        original = getattr(robot_models, name)

        def counted(*args, _original=original, _name=name, **kwargs):
            calls[_name] += 1
            return _original(*args, **kwargs)

        monkeypatch.setattr(robot_models, name, counted)
    rc = main(
        [
            "simulate",
            "--robot",
            "two_link_benchmark",
            "--laws",
            "torque_level",
            "--epsilon",
            "200",
            "--horizon",
            "0.002",
            "--out",
            str(tmp_path / "sim"),
            "--no-progress",
        ]
    )
    assert rc == 0
    assert calls == {"load_robot": 1, "derive": 1}
