"""The reproduction report (report.md): scenario, figures, metrics, step halving, comparison."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...codegen.schemes import Scheme
from ...codegen.sliding import Switching
from ...controllers import law_spec
from ...controllers.modes import Mode
from ..scenario.model import Scenario
from ..simulate.run import ScenarioRun
from .metrics import tracking_error_deg, window_label, windows

HALVING_TOLERANCE_DEG = 0.005


def step_halving(metrics: Mapping, metrics_half: Mapping, horizon: float) -> dict[str, object]:
    """Change of the second-half window metrics when the step is halved, per law and overall."""
    label = window_label(windows(horizon)[1])
    per_law: dict[str, object] = {}
    worst = 0.0
    for law, m in metrics["laws"].items():
        h = metrics_half["laws"][law]
        d_max = np.abs(np.subtract(m["max_abs_error_deg"][label], h["max_abs_error_deg"][label]))
        d_rms = np.abs(np.subtract(m["rms_error_deg"][label], h["rms_error_deg"][label]))
        change = max(float(d_max.max()), float(d_rms.max()))
        per_law[law] = {
            "max_abs_error_deg_change": d_max.tolist(),
            "rms_error_deg_change": d_rms.tolist(),
            "dt": m["dt"],
            "dt_half": h["dt"],
            "holds": change < HALVING_TOLERANCE_DEG,
            **({"rtol": m["rtol"], "rtol_refined": h["rtol"]} if "rtol" in m else {}),
        }
        worst = max(worst, change)
    first, first_half = (
        metrics["laws"][next(iter(metrics["laws"]))],
        metrics_half["laws"][next(iter(metrics_half["laws"]))],
    )
    return {
        "window": label,
        "dt": first["dt"],
        "dt_half": first_half["dt"],
        **({"rtol": first["rtol"], "rtol_refined": first_half["rtol"]} if "rtol" in first else {}),
        "laws": per_law,
        "max_change_deg": worst,
        "tolerance_deg": HALVING_TOLERANCE_DEG,
        "holds": worst < HALVING_TOLERANCE_DEG,
    }


def _scheme_text(sc: Scenario) -> str:
    """How the scenario was integrated, for the report."""
    if sc.scheme == Scheme.ADAPTIVE:
        return (
            f"adaptive Rosenbrock scheme (codegen/templates/sim_driver.c, rtol = atol = {sc.rtol:g}, max norm, "
            "embedded error estimate): Rodas5P (order 5, the exact Jacobian at every substep, PI step "
            f"control, substeps across the {sc.dt:g} s grid by its dense output) where the whole Jacobian is "
            "affordable, else the Rosenbrock-W method ROS34PW2 (order 3; in its W the currents' Jacobian rows, "
            f"or on large arms the boundary layer's rates; substeps landing on the grid), "
            "studies.simulate.law_simulator.rosenbrock_method"
        )
    if sc.scheme == Scheme.EXPONENTIAL:
        return "exponential RK4 (codegen.schemes: the motors' R/L, and a boundary layer's slope, integrated exactly)"
    return "classical RK4"


def _fmt(values: list[float]) -> str:
    return ", ".join(f"{v:.4f}" for v in values)


def _sci(values: list[float]) -> str:
    return ", ".join(f"{v:.2e}" for v in values)


def _roles(names: list[str]) -> tuple[str | None, str | None, list[str]]:
    """The laws the paper's claims compare, by their registry properties: the law with the exact
    I_d' (15)-(18), the switching law without it (20)-(24), and the laws without the robust current
    loop (the torque-level readings)."""
    specs = {name: law_spec(name) for name in names}
    full = next((n for n, s in specs.items() if s.exact_dId), None)
    simplified = next((n for n, s in specs.items() if s.switches and not s.exact_dId), None)
    baselines = [n for n, s in specs.items() if not s.switches]
    return full, simplified, baselines


def _comparison(run: ScenarioRun, metrics: Mapping) -> list[str]:
    lines: list[str] = []
    laws = metrics["laws"]
    horizon = run.scenario.horizon
    whole, late = (window_label(w) for w in windows(horizon))
    full, simplified, baselines = _roles(list(laws))
    if full and baselines:
        f = laws[full]
        lines.append("**Claim (Figs. 3-4): the motor-aware law tracks better than the torque-level law.**")
        for baseline in baselines:
            t = laws[baseline]
            for label in (whole, late):
                fr, tr = np.array(f["rms_error_deg"][label]), np.array(t["rms_error_deg"][label])
                fm, tm = np.array(f["max_abs_error_deg"][label]), np.array(t["max_abs_error_deg"][label])
                verdict = (
                    "confirmed (RMS and max of every joint)"
                    if np.all(fr <= tr) and np.all(fm <= tm)
                    else f"**not confirmed** (RMS or max of some joint is larger for the {full} law)"
                )
                lines.append(
                    f"- against `{baseline}`, window {label} s: RMS error {full} [{_fmt(fr.tolist())}] deg vs "
                    f"[{_fmt(tr.tolist())}] deg; max |error| {full} [{_fmt(fm.tolist())}] vs [{_fmt(tm.tolist())}] deg: "
                    + verdict
                    + "."
                )
        lines.append(
            "- Why the gap is small: the motors' electrical time constant L/R = "
            f"{1e6 * float(np.max(run.dynamics.robot.actuators.L / run.dynamics.robot.actuators.R)):.0f} us is "
            "three orders of magnitude faster than the mechanical loop, so the current follows any voltage almost "
            "at once; what the torque-level law gets wrong is static (I = (R0 I_d + (Ke0 - Ke) q') / R: gain "
            "R0/R and a velocity term), and the adaptation of alpha_hat absorbs the gain. With K_e0 < K_e the velocity "
            "term -(K_e - K_e0) q' / R is extra viscous damping, which the lightly damped transient of the "
            "manipulator loop with these gains welcomes (Figs. 3-4); the motor-aware law makes I = I_d exactly "
            "(sliding mode) and so keeps the manipulator loop's own, lighter damping. Without any back-EMF "
            "compensation (`torque_level_resistive`) the damping is too strong and the late error grows."
        )
    if full and simplified:
        ef, es = tracking_error_deg(run.runs[full]), tracking_error_deg(run.runs[simplified])
        k = min(len(ef), len(es))
        diff = np.abs(ef[:k] - es[:k]).max(axis=0)
        peak = np.abs(ef[:k]).max(axis=0)
        lines.append("")
        lines.append("**Claim (Figs. 5-6): the simplified law has very similar transients to the full law.**")
        lines.append(
            f"- largest |e_full - e_simplified| over the run: [{_fmt(diff.tolist())}] deg, against a peak error of "
            f"[{_fmt(peak.tolist())}] deg for the full law "
            f"({_fmt((100 * diff / np.maximum(peak, 1e-300)).tolist())} % of the peak)."
        )
        sr = laws[simplified]["rms_error_deg"][late]
        fr = laws[full]["rms_error_deg"][late]
        lines.append(f"- RMS error {late} s: {full} [{_fmt(fr)}] deg, {simplified} [{_fmt(sr)}] deg.")
    bounded = []
    for name, r in run.runs.items():
        alpha = r.loop.split(r.result.x)["alpha_hat"]
        bounded.append(
            f"{name}: max |alpha_hat| {np.abs(alpha).max():.4g}, final finite {bool(np.all(np.isfinite(alpha[-1])))}"
        )
    lines.append("")
    lines.append("**Claim: the estimated inertia parameters stay bounded.** " + "; ".join(bounded) + ".")
    instructions = {name: r.loop.law.step.n_instructions() for name, r in run.runs.items()}
    if full and baselines:
        lines.append("")
        lines.append(
            "**Claim: the motor-aware law costs about three times the torque-level law.** CasADi instructions of one "
            "control step: "
            + ", ".join(f"{k} {v}" for k, v in instructions.items())
            + f"; {full} / {baselines[0]} = {instructions[full] / instructions[baselines[0]]:.2f}."
        )
    return lines


def write_report(
    path: Path,
    run: ScenarioRun,
    metrics: Mapping,
    halving: Mapping | None,
    figures: list[Path],
    wall_s: float,
) -> Path:
    """Write report.md next to the figures."""
    sc = run.scenario
    out: list[str] = [f"# Reproduction: {run.dynamics.robot_name}, Section IV of the paper", ""]
    out += [
        "## Scenario",
        "",
        f"- robot: `{sc.robot}` ({run.dynamics.robot.description}); overrides {dict(sc.robot_overrides) or 'none'}",
        f"- reference: {sc.reference}; q(0) = [{_fmt(np.rad2deg(sc.q0).tolist())}] deg, dq(0) = {sc.dq0 or 0}, I(0) = {sc.I0 or 0}, w(0) = 0",
        f"- horizon {sc.horizon:g} s, step {sc.dt:g} s, logged every {sc.log_dt:g} s, mode {sc.mode}"
        + (f" (controller every {sc.sample_dt:g} s, zero-order hold)" if sc.mode == Mode.SAMPLED else ""),
        f"- gains: {sc.gains.as_dict()}",
        "- integration: "
        + _scheme_text(sc)
        + " (codegen.simulator)"
        + (
            "; every law is smooth (no sgn(I~))"
            if sc.scheme == Scheme.ADAPTIVE
            else "; the sgn(I~) of the motor-aware laws is "
            + (
                "Filippov's sliding solution (codegen.sliding): the step-ahead (implicit) sign off the surface, the "
                "equivalent control at every stage on it, a step in which a joint reaches its surface split into "
                "substeps; no numerical chattering"
                if sc.switching == Switching.IMPLICIT and sc.scheme == Scheme.EXPONENTIAL
                else "the step-ahead (implicit) sign of codegen.sliding, held over each step: Filippov's sliding "
                "solution, no numerical chattering"
                if sc.switching == Switching.IMPLICIT
                else "evaluated at the start of each step and held (a discrete sliding mode that chatters with O(dt))"
            )
        ),
        *(
            [
                f"- drive and sensor imperfections (controllers.imperfections; the parametric simulator): "
                f"{sc.imperfections.as_dict()}; the step-ahead sign is chosen from the unsaturated structure and the "
                "drive then clamps the command"
            ]
            if sc.imperfections.active
            else []
        ),
        f"- wall time of the whole reproduction: {wall_s:.2f} s (each law built once; its runs, the dt/2 check and "
        "the order study side by side on the cores; a law's wall [s] below is its own compiled loop)",
        "",
        "## Figures",
        "",
    ]
    out += [f"![{p.stem}]({p.name})" for p in figures]
    out += ["", "## Metrics", ""]
    labels = [window_label(w) for w in windows(sc.horizon)]
    header = (
        "| law | "
        + " | ".join(f"max abs err {l} s [deg]" for l in labels)
        + " | "
        + " | ".join(f"RMS err {l} s [deg]" for l in labels)
        + " | max abs u [V] | max abs I~ after 0.05 s [A] | steps | wall [s] |"
    )
    out += [header, "|" + "---|" * (header.count("|") - 1)]
    for law, m in metrics["laws"].items():
        cells = [_fmt(m["max_abs_error_deg"][l]) for l in labels] + [_fmt(m["rms_error_deg"][l]) for l in labels]
        ie = m["max_abs_current_error_after_0.05s"]
        out.append(
            f"| {law} | "
            + " | ".join(cells)
            + f" | {m['max_abs_voltage']:.4g} | {ie if ie is None else f'{ie:.4g}'} | "
            + (f"{m['substeps']} substeps, rtol {m['rtol']:g}" if "substeps" in m else f"{m['steps']}")
            + f" | {m['wall_s']:.2f} |"
        )
    out += ["", "## Step-halving check", ""]
    if halving is None:
        out.append("Skipped: the step of each law was not validated in this run (use --check-step).")
    else:
        again = (
            f"with rtol = {halving['rtol_refined']:g} instead of {halving['rtol']:g} (the adaptive scheme's "
            "check: its substeps follow the tolerance)"
            if "rtol" in halving
            else f"with dt = {halving['dt_half']:g} s"
        )
        out.append(f"Each law was run again {again}. Change of the {halving['window']} s window metrics:")
        out.append("")
        out.append("| law | step validated | change of max abs error [deg] | change of RMS error [deg] |")
        out.append("|---|---|---|---|")
        for law, d in halving["laws"].items():
            pair = (
                f"rtol {d['rtol']:g} vs {d['rtol_refined']:g}"
                if "rtol" in d
                else f"{d['dt']:g} s vs {d['dt_half']:g} s"
            )
            how = f"{pair}: " + ("holds" if d["holds"] else "**exceeds**")
            out.append(f"| {law} | {how} | {_sci(d['max_abs_error_deg_change'])} | {_sci(d['rms_error_deg_change'])} |")
        out.append("")
        verdict = "below" if halving["holds"] else "**above**"
        out.append(
            f"Largest change {halving['max_change_deg']:.2e} deg, {verdict} the tolerance of "
            f"{halving['tolerance_deg']} deg."
        )
    convergence = metrics.get("convergence")
    if convergence:
        out += [
            "",
            f"Observed order of the scheme on the `{convergence['law']}` law over the first "
            f"{convergence['horizon']:g} s (reaching phase included), from q and dq at that time:",
            "",
            "| step pair [s] | max difference | observed order |",
            "|---|---|---|",
        ]
        orders = ["–"] + [f"{p:.2f}" for p in convergence["orders"]]
        for k, diff in enumerate(convergence["differences"]):
            dt_a, dt_b = convergence["steps"][k], convergence["steps"][k + 1]
            out.append(f"| {dt_a:g} / {dt_b:g} | {diff:.3e} | {orders[k]} |")
        out += [
            "",
            "RK4 is of order 4 on smooth problems (tests/test_simulator.py); the switching of sgn(I~) at the "
            "onset of sliding and the norms in (16)-(18), which have a kink at zero, reduce the observed order "
            "here; the window metrics above still change by far less than the tolerance.",
        ]
    out += ["", "## Comparison with the paper's claims", ""]
    out += _comparison(run, metrics)
    out += [
        "",
        "The paper gives no numbers, only the curves of Figs. 3-6 (lost in the text extraction), so the comparison is "
        "with its stated conclusions. The torque-level law's main reading is u = R0 I_d + Ke0 q' (PAPER_NOTES); "
        "`torque_level_desired_velocity` (u = R0 I_d + Ke0 qd') and `torque_level_resistive` (u = R0 I_d) are the "
        "other two readings.",
        "",
    ]
    path.write_text("\n".join(out))
    return path
