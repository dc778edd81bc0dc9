"""Contracts written once: every ``__all__`` names what its module defines, and no module
decides by comparing strings against a law or robot name outside the registries."""

from __future__ import annotations

import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import controllers
import robot_models

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("robot_models", "controllers", "codegen", "studies")


def _modules() -> list[str]:
    names = []
    for package in PACKAGES:
        names.append(package)
        path = [str(ROOT / package)]
        names += [f"{package}.{m.name}" for m in pkgutil.iter_modules(path)]
    return sorted(names)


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
            exec(f"from {module_name} import *", namespace)  # noqa: S102 - the star import itself must work
        except Exception as exc:  # noqa: BLE001 - reported with the module's name
            problems.append(f"from {module_name} import * fails: {exc!r}")
    assert {"controllers", "controllers.certification", "robot_models", "codegen"} <= set(checked), checked
    assert not problems, "\n".join(problems)


def _comparison_patterns(names: list[str]) -> list[re.Pattern]:
    """A string literal holding ``name`` (or starting with it) compared with ==, !=, in, or startswith."""
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    literal = rf"""(['"])(?:{alternatives})\w*\1"""
    return [
        re.compile(rf"(?:==|!=)\s*{literal}"),  # x == "full"
        re.compile(rf"{literal}\s*(?:==|!=|\bin\b|\bnot\s+in\b)"),  # "full" == x, "full" in laws
        re.compile(rf"\bin\s*[\(\[\{{][^\)\]\}}]*{literal}"),  # x in ("full", ...)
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
    for line in ['LAWS["full"]', 'build(LAWS["torque_level" + suffix])', 'x = {"two_link_benchmark": f}']:
        assert not _hits(line, patterns), line


def test_no_comparison_against_law_or_robot_names_outside_the_registries():
    names = list(controllers.law_names()) + robot_models.list_robots()
    patterns = _comparison_patterns(names)
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for line in _hits(path.read_text(encoding="utf-8"), patterns):
                found.append(f"{path.relative_to(ROOT)}: {line}")
    assert not found, "decide by the registries' properties, not by names:\n" + "\n".join(found)


def test_a_factory_error_is_not_reported_as_a_bad_override(monkeypatch):
    """Only the override names are checked against the factory; its own errors pass unchanged."""
    from robot_models import catalogue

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


def test_the_cli_resolves_a_robot_once(monkeypatch, tmp_path):
    """``rled simulate --epsilon`` loads and derives its robot once and passes the Dynamics down."""
    from studies.cli import main

    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    calls = {"load_robot": 0, "derive": 0}
    for name in calls:
        original = getattr(robot_models, name)

        def counted(*args, _original=original, _name=name, **kwargs):
            calls[_name] += 1
            return _original(*args, **kwargs)

        monkeypatch.setattr(robot_models, name, counted)
    rc = main(["simulate", "--robot", "two_link_benchmark", "--laws", "torque_level", "--epsilon", "200",
               "--horizon", "0.002", "--out", str(tmp_path / "sim"), "--no-progress"])
    assert rc == 0
    assert calls == {"load_robot": 1, "derive": 1}
