"""The documentation site builds with ``mkdocs build --strict``: a broken link, a missing page, an
unresolvable API identifier or a notebook that does not render fails the build; and every public
function and class of the packages has an entry in the API reference."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("rled.robot_models", "rled.controllers", "rled.codegen", "rled.studies")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built once, strictly."""
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("mkdocs_jupyter")
    site = tmp_path_factory.mktemp("docs") / "site"
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return site


@pytest.mark.slow
def test_docs_build_strictly(site):
    api = (site / "api" / "studies" / "index.html").read_text()
    assert "ParametricSimulator" in api and "build_fmu" in api  # the API reference comes from the docstrings
    assert "--sampled" in (site / "commands" / "fmu" / "index.html").read_text()  # options from the parser
    assert (site / "notebooks" / "reproduction" / "index.html").is_file()


def public_modules() -> list[ModuleType]:
    """The packages and every submodule without an underscore-led part in its dotted name."""
    out = []
    for root in PACKAGES:
        package = importlib.import_module(root)
        out.append(package)
        for info in pkgutil.walk_packages(package.__path__, root + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                out.append(importlib.import_module(info.name))
    return out


def public_api() -> dict[str, set[str]]:
    """Each public function, class and class member -> the reference anchors that document it.

    Public: in a module with ``__all__``, its names; in one without, the names not starting with an
    underscore that the module defines itself. Of those, the functions and classes (constants
    are not required), and of every public class the methods, properties, class and static methods
    it defines without a leading underscore. An object is documented under the module that lists it
    or under the module that defines it (mkdocstrings' anchor is the dotted path)."""
    api: dict[str, set[str]] = {}
    for module in public_modules():
        names = getattr(module, "__all__", None)
        if names is None:
            names = [
                name
                for name, obj in vars(module).items()
                if not name.startswith("_")
                and (inspect.isfunction(obj) or inspect.isclass(obj))
                and obj.__module__ == module.__name__
            ]
        for name in names:
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            homes = {f"{module.__name__}.{name}", f"{obj.__module__}.{obj.__qualname__}"}
            api.setdefault(f"{obj.__module__}.{obj.__qualname__}", set()).update(homes)
            if inspect.isclass(obj):
                for member, value in vars(obj).items():
                    if not member.startswith("_") and (
                        inspect.isfunction(value) or isinstance(value, (property, classmethod, staticmethod))
                    ):
                        key = f"{obj.__module__}.{obj.__qualname__}.{member}"
                        api.setdefault(key, set()).update(f"{home}.{member}" for home in homes)
    return api


@pytest.mark.slow
def test_every_public_function_and_class_is_in_the_api_reference(site):
    anchors: set[str] = set()
    for page in (site / "api").rglob("*.html"):
        anchors |= set(re.findall(r'id="(rled\.[^"]+)"', page.read_text()))
    api = public_api()
    # the collection sees what it must (a public function, a class and its method, a protocol member)
    for known in (
        "rled.studies.jobs.fmu.build_fmu",
        "rled.studies.simulate.parametric_simulator.ParametricSimulator.run",
        "rled.robot_models.catalogue.LoadDefinition.standard",
        "rled.controllers.loop.MotorConstants.L",
    ):
        assert known in api, known
    assert "rled.studies.jobs.fmu._closed_loop" not in api
    missing = sorted(key for key, homes in api.items() if not homes & anchors)
    assert missing == [], (
        f"{len(missing)} of {len(api)} public functions, classes or members have no entry in the API "
        f"reference (a docstring puts them there; mkdocstrings hides undocumented objects): {missing}"
    )
