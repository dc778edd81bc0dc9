"""The control laws' step with the symbolic dynamics of another git revision, side by side.

``python -m benchmarks.laws_before_after [--ref main] [--robots ur5 panda] [--quick]``

Extracts ``robot_models/`` as committed at ``--ref`` into a temporary package
(``robot_models_before``), derives each robot with both versions in this one process, builds the
full and simplified laws on each (``controllers.build_law``, the same gains), and reports the
step's instructions and its compiled ns per call: both steps in one unit (double, strict flags,
-O2) and one C harness of case 2, run ``ROUNDS`` times with the order alternating; the table shows
the median and range of the rounds' medians. The voltages u of both steps must agree (the
controller states may hold other base parameters when the base-parameter choice changed).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .case_control_step import law_step_inputs
from .common import Context, Settings, casadi_nonzeros, fmt, fmt_range, max_rel_error, run_harness, summary, table

REPO = Path(__file__).resolve().parent.parent
ROUNDS = 4  # harness runs per law, alternating which version goes first


def load_revision(ref: str, into: Path):
    """``robot_models`` of git revision ``ref`` as the package ``robot_models_before``."""
    names = subprocess.run(
        ["git", "ls-tree", "--name-only", f"{ref}:robot_models"], cwd=REPO, check=True, capture_output=True, text=True
    ).stdout.split()
    package = into / "robot_models_before"
    package.mkdir(parents=True)
    for name in names:
        if name.endswith(".py"):
            text = subprocess.run(
                ["git", "show", f"{ref}:robot_models/{name}"], cwd=REPO, check=True, capture_output=True, text=True
            ).stdout
            (package / name).write_text(text)
    spec = importlib.util.spec_from_file_location(
        "robot_models_before", package / "__init__.py", submodule_search_locations=[str(package)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["robot_models_before"] = module
    spec.loader.exec_module(module)
    return module


def _dense(f, args) -> list[np.ndarray]:
    """Every output of ``f`` as dense values (the two versions may differ in structural zeros)."""
    return [np.array(o, dtype=float).ravel() for o in f.call([np.asarray(a, float) for a in args])]


def main(argv: list[str] | None = None) -> int:
    from rled import controllers, robot_models

    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.laws_before_after", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--ref", default="main", help="git revision of the 'before' robot_models (default main)")
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rled-before-after-") as tmp:
        work = Path(tmp)
        import os

        os.environ["RLED_CACHE_DIR"] = str(work / "cache")
        before = load_revision(args.ref, work / "src")
        ctx = Context(Settings.create(args.quick, work))
        from rled.studies.scenario.model import default_gains

        rows = []
        for robot_name in args.robots:
            robot = robot_models.load_robot(robot_name)
            versions = {f"before ({args.ref})": before.derive(robot), "after (this tree)": robot_models.derive(robot)}
            for law_name in ("full", "simplified"):
                laws = {
                    tag: controllers.build_law(law_name, dyn, default_gains(robot))
                    for tag, dyn in zip(("before", "after"), versions.values(), strict=False)
                }
                inputs = {tag: law_step_inputs(law) for tag, law in laws.items()}
                # One unit and one harness for both, timed one after the other, rounds alternating.
                unit = ctx.unit(
                    robot_name, f"{law_name}_before_after", "double", {tag: law.step for tag, law in laws.items()}
                )
                obj, _ = ctx.object(unit)
                samples: dict[str, list[float]] = {"before": [], "after": []}
                c_error = 0.0
                for round_ in range(ROUNDS):
                    order = ("before", "after") if round_ % 2 == 0 else ("after", "before")
                    h = run_harness(
                        unit,
                        obj,
                        {tag: inputs[tag] for tag in order},
                        work / "harness",
                        ctx.settings.c_target_s,
                        ctx.settings.reps,
                    )
                    for tag in order:
                        sym = unit.function(tag).name
                        samples[tag].append(h.ns[sym]["median"])
                        c_error = max(
                            c_error, max_rel_error(h.outputs[sym], casadi_nonzeros(laws[tag].step, inputs[tag]))
                        )
                nsb, nsa = summary(samples["before"]), summary(samples["after"])
                lb, la = laws["before"], laws["after"]
                # The voltages u (output 0) must agree; the states' parameter part may use other base parameters.
                same = max_rel_error(_dense(la.step, inputs["after"])[:1], _dense(lb.step, inputs["before"])[:1])
                rows.append(
                    [
                        robot_name,
                        law_name,
                        f"{lb.step.n_instructions():,}",
                        f"{la.step.n_instructions():,}",
                        fmt(la.step.n_instructions() / lb.step.n_instructions(), 3),
                        fmt_range(nsb),
                        fmt_range(nsa),
                        fmt(nsa["median"] / nsb["median"], 3),
                        f"{same:.1e}",
                        f"{c_error:.1e}",
                    ]
                )
                print(rows[-1], flush=True)
    print(
        table(
            [
                "robot",
                "law",
                f"step instr. before ({args.ref})",
                "step instr. after",
                "after / before",
                "C ns before",
                "C ns after",
                "after / before ns",
                "max rel. diff. of u",
                "C vs CasADi",
            ],
            rows,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
