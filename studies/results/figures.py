"""Figures of a run: the paper's Figs. 3-6 and diagnostics.

Drawn without pyplot (a ``Figure`` on the Agg canvas: files only, no display, nothing global),
with fixed margins instead of ``tight_layout`` (which measures every text twice), and with the
logged series thinned to a min/max envelope per horizontal pixel for the plot only: the
figure looks the same (every peak is kept), the metrics and .npz files use the full log.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...controllers import law_spec
from ..simulate.run import LawRun, ScenarioRun
from .metrics import tracking_error_deg

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PLOT_POINTS = 1200
"""Envelope bins of a plotted series: about one per horizontal pixel of the widest axes."""


def new_figure(figsize: tuple[float, float], **margins: float) -> Figure:
    """A figure on the Agg canvas (no pyplot), with ``subplots_adjust`` margins if given."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    if margins:
        fig.subplots_adjust(**margins)
    return fig


def save_figure(fig: Figure, path: Path, dpi: int, tight: bool = True) -> Path:
    """Write ``fig`` to ``path``; ``tight`` runs ``tight_layout`` first (figures of this module set
    their margins and pass False). A pyplot figure is closed afterwards."""
    import sys

    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot = sys.modules.get("matplotlib.pyplot")
    if pyplot is not None:
        pyplot.close(fig)  # no-op for a figure pyplot does not manage
    return path


def envelope(t: np.ndarray, y: np.ndarray, points: int = PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` thinned for plotting: per bin of consecutive samples its minimum and maximum,
    in time order, per column of ``y`` (K or K x m); unchanged when it has few samples."""
    t = np.asarray(t)
    y = np.asarray(y)
    k = t.shape[0]
    size = -(-k // points)
    if size <= 2:
        return t, y
    column = y.reshape(k, -1)
    bins = k // size
    head = column[: bins * size].reshape(bins, size, -1)
    first = np.argmin(head, axis=1)
    second = np.argmax(head, axis=1)
    lo, hi = np.minimum(first, second), np.maximum(first, second)
    base = (np.arange(bins) * size)[:, None]
    index = np.stack([base + lo, base + hi], axis=1).reshape(2 * bins, -1)  # (2 bins, m)
    tail = np.arange(bins * size, k)
    index = np.concatenate([index, np.repeat(tail[:, None], index.shape[1], axis=1)])
    cols = np.arange(index.shape[1])
    return t[index], column[index, cols].reshape((index.shape[0], *y.shape[1:]))


def _plot(ax, t: np.ndarray, y: np.ndarray, *args, **kwargs):
    """``ax.plot`` of the envelope of ``y`` (one column, or columns sharing ``t``)."""
    tt, yy = envelope(t, y)
    return ax.plot(tt, yy, *args, **kwargs)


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


def _clear(ax) -> None:
    """Remove what was drawn on ``ax`` but keep the axes: a figure drawn again for the next law or
    joint reuses its axes and ticks, whose construction is most of a figure's cost."""
    for artist in [*ax.lines, *ax.texts]:
        artist.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    ax.set_prop_cycle(None)  # the colours start again
    ax.relim()
    ax.set_autoscale_on(True)
    ax.set_axis_on()


def _error_figure(run: ScenarioRun, laws: list[str], joint: int, title: str, path: Path, fig: Figure) -> Path | None:
    present = [law for law in laws if law in run.runs]
    if not present:
        return None
    ax = fig.axes[0]
    _clear(ax)
    for law in present:
        r = run.runs[law]
        _plot(ax, r.result.t, tracking_error_deg(r)[:, joint], _style(r), label=_label(law, r), lw=1.2)
    ax.set_ylabel(f"q{joint + 1} - q{joint + 1}d [deg]")
    ax.set_title(title)
    ax.legend()
    return save_figure(fig, path, dpi=110, tight=False)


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
    fig = new_figure((7, 3.6), left=0.11, right=0.98, bottom=0.13, top=0.91)
    ax = fig.add_subplot()
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    for laws, joint, title, filename in specs:
        if joint < n:
            path = _error_figure(run, laws, joint, title, out_dir / filename, fig)
            if path:
                out.append(path)
    return out


def tracking_figure(run: ScenarioRun, out_dir: Path) -> Path:
    """Tracking errors of every joint for every law (used for robots other than the benchmark)."""
    n = run.dynamics.n
    height = 1.8 * n + 0.8
    fig = new_figure((7, height), left=0.12, right=0.98, bottom=0.55 / height, top=1 - 0.15 / height, hspace=0.12)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for law, r in run.runs.items():
        err = tracking_error_deg(r)
        for j in range(n):
            _plot(axes[j, 0], r.result.t, err[:, j], _style(r), label=_label(law, r), lw=1.0)
    for j in range(n):
        axes[j, 0].set_ylabel(f"e{j + 1} [deg]")
        axes[j, 0].grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    return save_figure(fig, out_dir / "tracking_errors.png", dpi=100, tight=False)


def diagnostic_figures(run: ScenarioRun, out_dir: Path) -> list[Path]:
    """Per law: currents against I_d, voltages, alpha_hat and delta_hat (one figure, drawn again per law)."""
    paths: list[Path] = []
    n = run.dynamics.n
    fig = new_figure((11, 6.5), left=0.06, right=0.985, bottom=0.08, top=0.89, hspace=0.38, wspace=0.16)
    axes = fig.subplots(2, 2)
    for a in axes.flat:
        a.grid(True, alpha=0.3)
        a.set_xlabel("time [s]")
    titles = ("armature currents I and fictitious currents I_d [A]", "voltages u [V]", "alpha_hat_ak")
    for ax, title in zip(axes.flat, titles, strict=False):
        ax.set_title(title)
    for law, r in run.runs.items():
        t, y = r.result.t, r.loop.split_outputs(r.result.y)
        parts = r.loop.split(r.result.x)
        for a in axes.flat:
            _clear(a)
        ax = axes[0, 0]
        for j in range(n):
            (line,) = _plot(ax, t, parts["I"][:, j], lw=0.8, label=f"I{j + 1}")
            _plot(ax, t, y["Id"][:, j], "--", color=line.get_color(), lw=0.8, label=f"Id{j + 1}")
        ax.legend(fontsize=7, ncol=2)
        ax = axes[0, 1]
        for j in range(n):
            _plot(ax, t, y["u"][:, j], lw=0.6, label=f"u{j + 1}")
        ax.legend(fontsize=7)
        _plot(axes[1, 0], t, parts["alpha_hat"], lw=0.8)
        ax = axes[1, 1]
        if "delta_hat" in parts:
            for i in range(3):
                d = parts["delta_hat"][:, i]
                _plot(ax, t, d / max(abs(d[0]), 1e-300), label=f"delta_hat{i + 1} / delta_hat{i + 1}(0)")
            ax.set_title("delta_hat (relative to initial value)")
            ax.legend(fontsize=7)
        else:
            ax.set_title("")
            ax.text(
                0.5, 0.5, "no delta_hat: this law neglects the motors", ha="center", va="center", transform=ax.transAxes
            )
            ax.set_axis_off()
        fig.suptitle(f"{run.dynamics.robot_name}: {_label(law, run.runs[law])}")
        paths.append(save_figure(fig, out_dir / f"diagnostics_{law}.png", dpi=90, tight=False))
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
