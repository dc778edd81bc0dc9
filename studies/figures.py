"""Figures of a run: the paper's Figs. 3-6 and diagnostics."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")  # files only; no display is assumed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers import law_spec  # noqa: E402

from .metrics import tracking_error_deg  # noqa: E402
from .run import LawRun, ScenarioRun  # noqa: E402



def save_figure(fig: plt.Figure, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def law_label(name: str) -> str:
    """The registry's label of a law, for legends and axis ticks."""
    return law_spec(name).label


def _label(key: str, law_run: LawRun) -> str:
    """The registry's label of the run's law; a run logged under another key (e.g. ``pil``) says so."""
    spec = law_run.loop.law.spec
    return spec.label if key == spec.name else f"{spec.label} ({key})"


def _style(law_run: LawRun) -> str:
    """Solid for the laws with the robust current loop, dotted for those that neglect the motors."""
    return "-" if law_run.loop.law.spec.switches else ":"


def _error_figure(run: ScenarioRun, laws: list[str], joint: int, title: str, path: Path) -> Path | None:
    present = [law for law in laws if law in run.runs]
    if not present:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for law in present:
        r = run.runs[law]
        ax.plot(r.result.t, tracking_error_deg(r)[:, joint], _style(r), label=_label(law, r), lw=1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"q{joint + 1} - q{joint + 1}d [deg]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    return save_figure(fig, path, dpi=110)


def paper_figures(run: ScenarioRun, out_dir: Path) -> list[Path]:
    """fig3_joint1.png, fig4_joint2.png (full vs torque-level), fig5/fig6 (simplified)."""
    out: list[Path] = []
    n = run.dynamics.n
    specs = [
        (["full", "torque_level"], 0, "Fig. 3: error comparison for joint 1", "fig3_joint1.png"),
        (["full", "torque_level"], 1, "Fig. 4: error comparison for joint 2", "fig4_joint2.png"),
        (["simplified"], 0, "Fig. 5: tracking error of joint 1, simplified law", "fig5_joint1_simplified.png"),
        (["simplified"], 1, "Fig. 6: tracking error of joint 2, simplified law", "fig6_joint2_simplified.png"),
    ]
    for laws, joint, title, filename in specs:
        if joint < n:
            path = _error_figure(run, laws, joint, title, out_dir / filename)
            if path:
                out.append(path)
    return out


def tracking_figure(run: ScenarioRun, out_dir: Path) -> Path:
    """Tracking errors of every joint for every law (used for robots other than the benchmark)."""
    n = run.dynamics.n
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.8 * n + 0.8), sharex=True, squeeze=False)
    for law, r in run.runs.items():
        err = tracking_error_deg(r)
        for j in range(n):
            axes[j, 0].plot(r.result.t, err[:, j], _style(r), label=_label(law, r), lw=1.0)
    for j in range(n):
        axes[j, 0].set_ylabel(f"e{j + 1} [deg]")
        axes[j, 0].grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    return save_figure(fig, out_dir / "tracking_errors.png", dpi=100)


def diagnostic_figures(run: ScenarioRun, out_dir: Path) -> list[Path]:
    """Per law: currents against I_d, voltages, alpha_hat and delta_hat."""
    paths: list[Path] = []
    n = run.dynamics.n
    for law, r in run.runs.items():
        t, y = r.result.t, r.loop.split_outputs(r.result.y)
        parts = r.loop.split(r.result.x)
        fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
        ax = axes[0, 0]
        for j in range(n):
            (line,) = ax.plot(t, parts["I"][:, j], lw=0.8, label=f"I{j + 1}")
            ax.plot(t, y["Id"][:, j], "--", color=line.get_color(), lw=0.8, label=f"Id{j + 1}")
        ax.set_title("armature currents I and fictitious currents I_d [A]")
        ax.legend(fontsize=7, ncol=2)
        ax = axes[0, 1]
        for j in range(n):
            ax.plot(t, y["u"][:, j], lw=0.6, label=f"u{j + 1}")
        ax.set_title("voltages u [V]")
        ax.legend(fontsize=7)
        ax = axes[1, 0]
        ax.plot(t, parts["alpha_hat"], lw=0.8)
        ax.set_title("alpha_hat_ak")
        ax = axes[1, 1]
        if "delta_hat" in parts:
            for i in range(3):
                d = parts["delta_hat"][:, i]
                ax.plot(t, d / max(abs(d[0]), 1e-300), label=f"delta_hat{i + 1} / delta_hat{i + 1}(0)")
            ax.set_title("delta_hat (relative to initial value)")
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no delta_hat: this law neglects the motors", ha="center", va="center")
            ax.set_axis_off()
        for a in axes.flat:
            a.grid(True, alpha=0.3)
            a.set_xlabel("time [s]")
        fig.suptitle(f"{run.dynamics.robot_name}: {_label(law, run.runs[law])}")
        paths.append(save_figure(fig, out_dir / f"diagnostics_{law}.png", dpi=90))
    return paths


def save_timeseries(run: ScenarioRun, out_dir: Path) -> list[Path]:
    """One .npz per law: t, x, y, the tracking error in degrees and the state layout."""
    paths = []
    for law, r in run.runs.items():
        path = out_dir / f"timeseries_{law}.npz"
        np.savez_compressed(
            path,
            t=r.result.t,
            x=r.result.x,
            y=r.result.y,
            error_deg=tracking_error_deg(r),
            state_layout=np.array([f"{k}:{a}:{b}" for k, a, b in r.loop.law.state_layout]),
            output_layout=np.array(r.loop.output_layout),
        )
        paths.append(path)
    return paths


FIGURE_SETS: dict[str, Callable[[ScenarioRun, Path], list[Path]]] = {
    "paper": paper_figures,
    "tracking": lambda run, out_dir: [tracking_figure(run, out_dir)],
}
"""Figure sets a ``Scenario.figures`` may name (the diagnostics are drawn for every scenario)."""


def figure_set(name: str) -> Callable[[ScenarioRun, Path], list[Path]]:
    """The figure set ``name``; ValueError naming the valid sets otherwise."""
    try:
        return FIGURE_SETS[name]
    except KeyError:
        raise ValueError(f"unknown figure set {name!r}; valid sets are {sorted(FIGURE_SETS)}") from None
