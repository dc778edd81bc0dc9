"""Tracking and effort metrics of a run, as written to metrics.json."""

from __future__ import annotations

import numpy as np

from ..simulate.run import LawRun, ScenarioRun

CURRENT_SETTLING_S = 0.05


def windows(horizon: float) -> list[tuple[float, float]]:
    """The metric windows: the whole run and its second half (0-10 and 5-10 s for the paper)."""
    return [(0.0, horizon), (0.5 * horizon, horizon)]


def window_label(window: tuple[float, float]) -> str:
    """'0-10' style label of a window in seconds."""
    return "-".join(f"{x:g}" for x in window)


def tracking_error_deg(run: LawRun) -> np.ndarray:
    """q - q_d of every joint in degrees, at the logged instants (K x n)."""
    qd = run.loop.split_outputs(run.result.y)["qd"]
    return np.rad2deg(run.loop.split(run.result.x)["q"] - qd)


def law_metrics(run: LawRun, horizon: float) -> dict[str, object]:
    """The metrics of one law: window errors, final estimates, effort, cost."""
    t = run.result.t
    err = tracking_error_deg(run)
    y = run.loop.split_outputs(run.result.y)
    parts = run.loop.split(run.result.x)
    max_abs, rms = {}, {}
    for window in windows(horizon):
        mask = (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
        label = window_label(window)
        max_abs[label] = np.abs(err[mask]).max(axis=0).tolist()
        rms[label] = np.sqrt(np.mean(err[mask] ** 2, axis=0)).tolist()
    settled = t > CURRENT_SETTLING_S
    current_error = y["Itilde"]
    drive = {}
    if "u_applied" in y:  # a loop with drive limits (controllers.imperfections)
        drive = {
            "max_abs_applied_voltage": float(np.abs(y["u_applied"]).max()),
            "saturated_fraction": saturated_fraction(y["u"], y["u_applied"]),
        }
    return {
        **drive,
        "max_abs_error_deg": max_abs,
        "rms_error_deg": rms,
        "final_alpha_hat": parts["alpha_hat"][-1].tolist(),
        "final_delta_hat": parts["delta_hat"][-1].tolist() if "delta_hat" in parts else None,
        "max_abs_voltage": float(np.abs(y["u"]).max()),
        "max_abs_current": float(np.abs(parts["I"]).max()),
        "max_abs_current_error_after_0.05s": float(np.abs(current_error[settled]).max()) if settled.any() else None,
        "steps": int(run.result.steps),
        "dt": float(run.result.dt),
        **(
            {"rtol": run.result.rtol, "substeps": run.result.substeps, "rejected_substeps": run.result.rejected}
            if run.result.rtol is not None
            else {}
        ),
        "wall_s": float(run.result.wall_s),
    }


def saturated_fraction(command: np.ndarray, applied: np.ndarray) -> float:
    """The fraction of the logged instants at which the drive clamps the command of at least one
    joint (applied voltage != command; the voltage limit or the current limit acting)."""
    return float(np.mean(np.any(applied != command, axis=1)))


def scenario_metrics(run: ScenarioRun) -> dict[str, object]:
    """``{"scenario": {...}, "laws": {name: metrics}}`` for metrics.json."""
    return {
        "scenario": run.scenario.as_dict(),
        "laws": {name: law_metrics(r, run.scenario.horizon) for name, r in run.runs.items()},
    }
