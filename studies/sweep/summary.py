"""A sweep's outputs: results.parquet, summary.json, figures and report.md, from the batch files."""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ...codegen.compiler import write_atomic
from ...controllers.reference import DEFAULT_HORIZON
from ..results.figures import law_label, save_figure
from ..results.metrics import window_label, windows
from .spec import GAIN_DIMENSIONS, IMPERFECTION_DIMENSIONS, SweepSpec
from .store import SweepStore

log = logging.getLogger(__name__)

PAIRS = (
    ("full", "torque_level", "motor-aware (full) vs torque-level"),
    ("simplified", "torque_level", "simplified vs torque-level"),
    ("full", "simplified", "full (exact dI_d/dt) vs simplified"),
)
"""(better candidate, baseline, title) comparisons the report makes when both laws are swept."""


class SweepTable:
    """Column access to the results table with the derived worst-joint error of the last window."""

    def __init__(self, table: pa.Table, spec: SweepSpec, n: int) -> None:
        self.table = table
        self.spec = spec
        self.window = window_label(windows(spec.horizon)[-1])
        self.law = np.array(table.column("law").to_pylist(), dtype=object)
        self.sample = table.column("sample").to_numpy()
        self.ok = np.array(table.column("status").to_pylist(), dtype=object) == "ok"
        self.diverged = table.column("diverged").to_numpy(zero_copy_only=False)
        self.rms = self._worst("rms_error", n)
        self.max = self._worst("max_abs_error", n)
        self.has_drive = "saturated_fraction" in table.column_names
        self.saturated = (
            self.column("saturated_fraction") if self.has_drive else np.zeros(table.num_rows)
        )  # time fraction the drive clamps (metrics.saturated_fraction)

    def _worst(self, family: str, n: int) -> np.ndarray:
        cols = [self.table.column(f"{family}_deg_{self.window}_joint{j + 1}").to_numpy() for j in range(n)]
        return np.max(np.vstack(cols), axis=0)

    def column(self, name: str) -> np.ndarray:
        """The column ``name`` as a NumPy array."""
        return self.table.column(name).to_numpy(zero_copy_only=False)

    def by_sample(self, law: str, values: np.ndarray) -> dict[int, float]:
        """Sample index -> value of ``values`` over the rows of ``law``."""
        mask = self.law == law
        return dict(zip(self.sample[mask].tolist(), values[mask].tolist(), strict=False))


def _stats(values: np.ndarray) -> dict[str, float | None]:
    values = values[np.isfinite(values)]
    if not values.size:
        return {"median": None, "p90": None, "max": None}
    return {"median": float(np.median(values)), "p90": float(np.percentile(values, 90)), "max": float(values.max())}


def law_summary(t: SweepTable) -> dict[str, dict]:
    """Per law: counts, fraction diverged, statistics of the worst-joint last-window RMS and max error."""
    out = {}
    for law in t.spec.laws:
        mask = t.law == law
        out[law] = {
            "samples": int(mask.sum()),
            "ok": int((mask & t.ok).sum()),
            "diverged": int((mask & t.diverged).sum()),
            "fraction_diverged": float(t.diverged[mask].mean()) if mask.any() else None,
            # any saturation: the drive clamped the command at one logged instant or more
            "fraction_saturated": float(np.mean(t.saturated[mask & t.ok] > 0)) if (mask & t.ok).any() else None,
            "saturated_time_fraction": _stats(t.saturated[mask & t.ok]),
            f"rms_error_deg_{t.window}_worst_joint": _stats(t.rms[mask & t.ok]),
            f"max_abs_error_deg_{t.window}_worst_joint": _stats(t.max[mask & t.ok]),
        }
    return out


def by_imperfection(t: SweepTable) -> dict[str, list[dict]]:
    """Per swept imperfection (``spec.IMPERFECTION_DIMENSIONS``), per value and law: samples,
    diverged, median worst-joint RMS and max error, median saturated time fraction."""
    out: dict[str, list[dict]] = {}
    for d in t.spec.dimensions:
        if d.name not in IMPERFECTION_DIMENSIONS:
            continue
        x = t.column(d.name)
        values = np.unique(x)
        if values.size > 8:  # a distribution: quartiles
            edges = np.quantile(x, [0, 0.25, 0.5, 0.75, 1])
            groups = [
                (float(lo), float(hi), (x >= lo) & ((x < hi) | (i == 3)))
                for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=False))
            ]
        else:
            groups = [(float(v), float(v), x == v) for v in values]
        rows = []
        for lo, hi, m in groups:
            for law in t.spec.laws:
                k = m & (t.law == law)
                ok = k & t.ok
                rows.append(
                    {
                        "low": lo,
                        "high": hi,
                        "law": law,
                        "samples": int(k.sum()),
                        "diverged": int((k & t.diverged).sum()),
                        "median_rms_deg": float(np.median(t.rms[ok])) if ok.any() else None,
                        "median_max_abs_deg": float(np.median(t.max[ok])) if ok.any() else None,
                        "median_saturated_time": float(np.median(t.saturated[ok])) if ok.any() else None,
                    }
                )
        out[d.name] = rows
    return out


def _paired(t: SweepTable, a: str, b: str, error: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples both laws finished, and their worst-joint errors."""
    ra, rb = t.by_sample(a, np.where(t.ok, error, np.nan)), t.by_sample(b, np.where(t.ok, error, np.nan))
    common = np.array(sorted(s for s in ra if s in rb and np.isfinite(ra[s]) and np.isfinite(rb[s])), dtype=int)
    return common, np.array([ra[s] for s in common]), np.array([rb[s] for s in common])


def comparisons(t: SweepTable) -> list[dict]:
    """How often and by how much law a beats law b (ratio = b's error / a's), in RMS and in max error."""
    out = []
    for (a, b, title), (metric, error) in (
        (p, m) for p in PAIRS for m in (("RMS error", t.rms), ("max |error|", t.max))
    ):
        if a not in t.spec.laws or b not in t.spec.laws:
            continue
        samples, ea, eb = _paired(t, a, b, error)
        entry: dict[str, object] = {
            "a": a,
            "b": b,
            "metric": metric,
            "title": f"{title}, {metric}",
            "paired_samples": int(samples.size),
        }
        if samples.size:
            ratio = eb / np.maximum(ea, 1e-300)
            entry.update(
                {
                    "fraction_a_better": float(np.mean(ea < eb)),
                    "median_ratio_b_over_a": float(np.median(ratio)),
                    "min_ratio": float(ratio.min()),
                    "max_ratio": float(ratio.max()),
                    "median_difference_b_minus_a_deg": float(np.median(eb - ea)),
                    "largest_difference_b_minus_a_deg": float((eb - ea)[np.argmax(np.abs(eb - ea))]),
                    "by_parameter": _by_parameter(t, samples, ratio, eb - ea),
                }
            )
        diverged_b_only = [
            s
            for s in t.by_sample(b, t.diverged.astype(float)).items()
            if s[1] and not t.by_sample(a, t.diverged.astype(float)).get(s[0], 1.0)
        ]
        entry["b_diverged_a_not"] = len(diverged_b_only)
        out.append(entry)
    return out


def _by_parameter(
    t: SweepTable, samples: np.ndarray, ratio: np.ndarray, difference: np.ndarray
) -> dict[str, list[dict]]:
    """Median ratio and difference per value (grid) or per quartile (continuous) of every swept parameter."""
    out = {}
    row_of = {s: i for i, s in enumerate(t.sample.tolist())}  # a sample's parameters are the same in every row
    rows = np.array([row_of[s] for s in samples.tolist()], dtype=int)
    for d in t.spec.dimensions:
        values = t.column(d.name)[rows]
        distinct = np.unique(values)
        if distinct.size <= 8:
            groups = [(float(v), float(v), values == v) for v in distinct]
        else:
            edges = np.quantile(values, [0, 0.25, 0.5, 0.75, 1])
            groups = [
                (float(lo), float(hi), (values >= lo) & ((values < hi) | (i == 3)))
                for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=False))
            ]
        out[d.name] = [
            {
                "low": lo,
                "high": hi,
                "samples": int(m.sum()),
                "median_ratio": float(np.median(ratio[m])) if m.any() else None,
                "median_difference_deg": float(np.median(difference[m])) if m.any() else None,
            }
            for lo, hi, m in groups
        ]
    return out


def figures(t: SweepTable, fig_dir: Path) -> list[Path]:
    """Box plots per law, error against each parameter, gain heat maps, fraction diverged."""
    fig_dir.mkdir(exist_ok=True)
    laws = list(t.spec.laws)
    paths = []
    for values, what, name in ((t.rms, "RMS", "box_rms_error.png"), (t.max, "max |error|", "box_max_abs_error.png")):
        fig, ax = plt.subplots(figsize=(7, 3.8))
        data = [values[(t.law == law) & t.ok] for law in laws]
        ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
        ax.set_xticks(range(1, len(laws) + 1), [law_label(law) for law in laws], rotation=10, fontsize=8)
        if all(d.size and np.all(d > 0) for d in data):
            ax.set_yscale("log")
        ax.set_ylabel(f"{what} error {t.window} s, worst joint [deg]")
        ax.set_title(f"{what} tracking error across {len(set(t.sample.tolist()))} samples")
        ax.grid(True, alpha=0.3)
        paths.append(save_figure(fig, fig_dir / name, dpi=110))
    for d in t.spec.dimensions:
        x = t.column(d.name)
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for law in laws:
            m = (t.law == law) & t.ok
            ax.plot(x[m], t.rms[m], "o", ms=3, alpha=0.7, label=law_label(law))
        ax.set_xlabel(d.name)
        ax.set_ylabel(f"RMS error {t.window} s [deg]")
        if np.all(t.rms[t.ok] > 0) and t.ok.any():
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        paths.append(save_figure(fig, fig_dir / f"error_vs_{d.name}.png", dpi=110))
    gains = [d for d in t.spec.dimensions if d.name in GAIN_DIMENSIONS]
    if t.spec.mode == "grid" and len(gains) == 2 and len(t.spec.dimensions) == 2:
        gx, gy = gains
        for law in laws:
            grid = np.full((len(gy.values), len(gx.values)), np.nan)
            m = t.law == law
            for xv, yv, e, ok in zip(t.column(gx.name)[m], t.column(gy.name)[m], t.rms[m], t.ok[m], strict=False):
                grid[gy.values.index(yv), gx.values.index(xv)] = e if ok else np.nan
            fig, ax = plt.subplots(figsize=(5, 4))
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(gx.values)), [f"{v:g}" for v in gx.values])
            ax.set_yticks(range(len(gy.values)), [f"{v:g}" for v in gy.values])
            ax.set_xlabel(gx.name)
            ax.set_ylabel(gy.name)
            ax.set_title(f"{law_label(law)}: RMS error {t.window} s [deg] (blank: diverged)", fontsize=8)
            fig.colorbar(im, ax=ax)
            paths.append(save_figure(fig, fig_dir / f"heatmap_{gx.name}_{gy.name}_{law}.png", dpi=110))
    fig, ax = plt.subplots(figsize=(6, 3.4))
    fractions = [float(t.diverged[t.law == law].mean()) for law in laws]
    saturated = [float(np.mean((t.saturated > 0)[t.law == law])) for law in laws]  # a diverged sample counts as not
    width = 0.38
    ax.bar(np.arange(len(laws)) - width / 2, fractions, width, label="diverged")
    ax.bar(np.arange(len(laws)) + width / 2, saturated, width, label="drive clamped the command (any instant)")
    ax.set_xticks(range(len(laws)), [law_label(law) for law in laws], rotation=10, fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction of samples")
    ax.legend(fontsize=7)
    ax.set_title(
        "Divergence and drive saturation" + ("" if t.has_drive else " (ideal drives in this sweep)"), fontsize=9
    )
    paths.append(save_figure(fig, fig_dir / "fraction_diverged.png", dpi=110))
    if t.has_drive:
        for d in t.spec.dimensions:
            if d.name not in ("voltage_limit", "current_limit"):
                continue
            fig, ax = plt.subplots(figsize=(6, 3.4))
            x = t.column(d.name)
            for law in laws:
                m = (t.law == law) & t.ok
                ax.plot(x[m], t.saturated[m], "o", ms=4, alpha=0.7, label=law_label(law))
            ax.set_xlabel(f"{d.name} (0: none)")
            ax.set_ylabel("time fraction the drive clamps")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
            paths.append(save_figure(fig, fig_dir / f"saturated_vs_{d.name}.png", dpi=110))
    return paths


def number_or_na(x: object, fmt: str = ".4g") -> str:
    """``x`` formatted with ``fmt`` for a report, or "n/a" for a missing value (None)."""
    return "n/a" if x is None else format(x, fmt)


def report_text(summary: Mapping, figure_paths: Sequence[Path], out: Path) -> str:
    """report.md: the paper's questions answered across the sample set."""
    spec = summary["spec"]
    window = summary["window"]
    lines = [
        f"# Sweep `{spec['name']}`",
        "",
        f"{summary['samples']} samples ({spec['mode']}, seed {spec['seed']}), horizon {spec['base'].get('horizon', DEFAULT_HORIZON)} s, "
        f"laws {', '.join(spec['laws'])}. Errors are the worst joint's, over the window {window} s. "
        f"Swept: {', '.join(spec['dimensions']) or 'nothing (the base scenario repeated)'}.",
        "",
        "## Per law",
        "",
        "Saturated: the fraction of finished samples in which the drive clamped the command at "
        "least once (voltage or current limit), and the median over them of the fraction of logged instants it "
        "did (0 with ideal drives).",
        "",
        "| law | samples | diverged | saturated (any) | median saturated time | median RMS [deg] | p90 RMS | max RMS "
        "| median max-abs [deg] | max max-abs |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for law, s in summary["laws"].items():
        r, m = s[f"rms_error_deg_{window}_worst_joint"], s[f"max_abs_error_deg_{window}_worst_joint"]
        lines.append(
            f"| {law} | {s['samples']} | {s['diverged']} | {number_or_na(s.get('fraction_saturated'), '.3g')} | "
            f"{number_or_na(s.get('saturated_time_fraction', {}).get('median'), '.3g')} | {number_or_na(r['median'])} | "
            f"{number_or_na(r['p90'])} | {number_or_na(r['max'])} | {number_or_na(m['median'])} | {number_or_na(m['max'])} |"
        )
    lines += ["", "## Does one law beat another, how often, by how much, and where?", ""]
    if not summary["comparisons"]:
        lines.append("No pair of the laws full, simplified, torque_level was swept together.")
    for c in summary["comparisons"]:
        lines.append(f"### {c['title']}")
        lines.append("")
        if not c["paired_samples"]:
            lines.append(
                f"No sample finished under both laws ({c['b']} diverged without {c['a']}: {c['b_diverged_a_not']})."
            )
            lines.append("")
            continue
        lines.append(
            f"{c['a']} has the smaller {c['metric']} in {100 * c['fraction_a_better']:.1f} % of {c['paired_samples']} samples; "
            f"the error ratio {c['b']}/{c['a']} has median {c['median_ratio_b_over_a']:.6g} "
            f"(range {c['min_ratio']:.6g} to {c['max_ratio']:.6g}); the difference {c['b']} - {c['a']} has median "
            f"{c['median_difference_b_minus_a_deg']:.3g} deg, largest {c['largest_difference_b_minus_a_deg']:.3g} deg. "
            f"{c['b']} diverged where {c['a']} did not in "
            f"{c['b_diverged_a_not']} samples."
        )
        for name, bins in c["by_parameter"].items():
            lines += [
                "",
                f"{c['b']} against {c['a']} by `{name}`:",
                "",
                "| from | to | samples | median ratio | median difference [deg] |",
                "|---|---|---|---|---|",
            ]
            lines += [
                f"| {b['low']:.4g} | {b['high']:.4g} | {b['samples']} | {number_or_na(b['median_ratio'], '.6g')} | "
                f"{number_or_na(b['median_difference_deg'], '.3g')} |"
                for b in bins
            ]
        lines.append("")
    for name, rows in summary.get("by_imperfection", {}).items():
        lines += [
            f"## What `{name}` does",
            "",
            f"Worst-joint errors over {window} s of the finished samples; saturated "
            "time: the median fraction of logged instants at which the drive clamped the command.",
            "",
            "| from | to | law | samples | diverged | median RMS [deg] | median max-abs [deg] | median saturated time |",
            "|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['low']:.4g} | {r['high']:.4g} | {r['law']} | {r['samples']} | {r['diverged']} | "
            f"{number_or_na(r['median_rms_deg'])} | {number_or_na(r['median_max_abs_deg'])} | {number_or_na(r['median_saturated_time'], '.3g')} |"
            for r in rows
        ]
        lines.append("")
    lines += ["## Figures", ""] + [f"![{p.stem}]({p.relative_to(out)})" for p in figure_paths]
    t = summary["timing"]
    lines += [
        "",
        "## Run",
        "",
        f"Evaluated {t['batches_run_now']} of {summary['batches']} batches in this run, "
        f"{t['evaluate_s']:.1f} s (cluster start-up {t['cluster_start_s']:.1f} s, workers' set-up "
        f"{t.get('worker_setup_s', 0.0):.1f} s). {t.get('libraries', 0)} compiled libraries served every sample "
        f"(one per law and reference variant; {t.get('libraries_compiled', 0)} compiled in this run, in "
        f"{t.get('prepare_libraries_s', 0.0):.1f} s before the tasks were sent, the rest from the cache): "
        "the numbers of each sample are run-time inputs.",
        "",
    ]
    return "\n".join(lines)


def write_outputs(store: SweepStore, spec: SweepSpec, n: int, columns: Sequence[str], timing: Mapping) -> list[Path]:
    """results.parquet, summary.json, figures/*.png and report.md in the sweep directory."""
    out = store.out
    table = store.results()
    results = out / "results.parquet"
    write_atomic(results, lambda p: pq.write_table(table, p))
    t = SweepTable(table, spec, n)
    summary = {
        "spec": spec.as_dict(),
        "samples": int(store.manifest["samples"]),
        "batches": len(store.ranges),
        "window": t.window,
        "laws": law_summary(t),
        "comparisons": comparisons(t),
        "by_imperfection": by_imperfection(t),
        "timing": {**timing, "batch_wall_s_total": float(np.nansum(store.batch_wall_s()))},
    }
    summary_path = out / "summary.json"
    write_atomic(summary_path, json.dumps(summary, indent=2))
    figure_paths = figures(t, out / "figures")
    report = out / "report.md"
    write_atomic(report, report_text(summary, figure_paths, out))
    return [results, summary_path, *figure_paths, report]
