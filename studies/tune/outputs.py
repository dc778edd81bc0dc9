"""A tuning's results: tuned-gains/<law>.toml, history.parquet, comparison.parquet, summary.json,
figures/ and report.md, committed into the tuning's directory through the owned-output mechanism
(``studies.results.owned_output``: assembled aside, moved into place whole, with a manifest; the
tuning's ``state/`` stays where it is)."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..results.figures import law_label, save_figure
from ..results.owned_output import owned_output
from ..sweep.summary import number_or_na
from .gain_sets import gains_toml, reference_gains, tuned_gains
from .objective import CONSTRAINT_TIER, sample_errors, score, statistic
from .tuning_spec import TuneSpec

log = logging.getLogger(__name__)

GAINS_DIR = "tuned-gains"
CHECKPOINTS = (0.25, 0.5, 1.0)
"""Fractions of the budget at which the report ranks the laws by their best tuning objective."""


def _stats(values: np.ndarray) -> dict[str, float | None]:
    values = values[np.isfinite(values)]
    if not values.size:
        return {"mean": None, "median": None, "p90": None, "worst": None}
    return {
        "mean": float(values.mean()),
        "median": float(np.median(values)),
        "p90": float(np.percentile(values, 90)),
        "worst": float(values.max()),
    }


def _column(rows: Sequence[Mapping[str, Any]], name: str) -> np.ndarray:
    return np.array([np.nan if r.get(name) is None else float(r[name]) for r in rows], dtype=float)


def held_out_summary(spec: TuneSpec, n: int, comparison: pa.Table) -> dict:
    """Per law and gain set on the held-out samples: counts, the objective's statistic, the
    error's distribution, the constraints' worst values; and the tuned laws compared in pairs.

    Each row is also judged as it was tuned (``objective.score`` over the held-out samples):
    ``feasible`` (every sample finished, every hard constraint holds on every held-out sample) and
    ``score`` (the objective plus the penalties, the fitness the search minimised). The winner is
    the feasible tuned law of least score; a tuned law that breaks a hard limit on samples it was
    not tuned on is listed under ``infeasible``, never the winner, however small its error."""
    rows = comparison.to_pylist()
    out: dict[str, Any] = {"samples": spec.held_out_samples, "seed": spec.held_out_seed, "rows": {}}
    errors: dict[tuple[str, str], dict[int, float]] = {}
    for law in spec.laws:
        for gain_set in ("tuned", "paper"):
            mine = sorted((r for r in rows if r["law"] == law and r["gain_set"] == gain_set), key=lambda r: r["sample"])
            if not mine:
                continue
            e = sample_errors(mine, spec.objective, spec.sweep.horizon, n)
            errors[(law, gain_set)] = {int(r["sample"]): float(v) for r, v in zip(mine, e, strict=True)}
            failed = int(sum(r["status"] != "ok" for r in mine))
            judged = score(mine, spec, n)
            entry = {
                "samples": len(mine),
                "failed": failed,
                "objective": None if failed else statistic(e, spec.objective),
                "feasible": judged.feasible,
                "score": judged.fitness if judged.feasible else None,
                "error_deg": _stats(e),
                "max_abs_voltage": _stats(_column(mine, "max_abs_voltage")),
                "constraints": {
                    c.metric: {
                        "worst": _stats(_column(mine, _metric_column(c.metric)))["worst"],
                        "max": c.limit,
                        "mode": c.mode,
                        "fraction_over": float(np.mean(_column(mine, _metric_column(c.metric)) > c.limit)),
                    }
                    for c in spec.constraints
                },
            }
            out["rows"].setdefault(law, {})[gain_set] = entry
    pairs = []
    tuned = [law for law in spec.laws if (law, "tuned") in errors]
    for i, a in enumerate(tuned):
        for b in tuned[i + 1 :]:
            ea, eb = errors[(a, "tuned")], errors[(b, "tuned")]
            common = sorted(s for s in ea if s in eb and math.isfinite(ea[s]) and math.isfinite(eb[s]))
            pair: dict[str, object] = {"a": a, "b": b, "paired_samples": len(common)}
            if common:
                xa, xb = np.array([ea[s] for s in common]), np.array([eb[s] for s in common])
                pair.update(
                    {
                        "fraction_a_better": float(np.mean(xa < xb)),
                        "median_ratio_b_over_a": float(np.median(xb / np.maximum(xa, 1e-300))),
                        "median_difference_b_minus_a_deg": float(np.median(xb - xa)),
                    }
                )
            pairs.append(pair)
    out["pairs"] = pairs
    tuned_rows = {law: v["tuned"] for law, v in out["rows"].items() if "tuned" in v}
    out["infeasible"] = [
        {
            "law": law,
            "failed": r["failed"],
            "broken": {
                metric: c
                for metric, c in r["constraints"].items()
                if c["mode"] == "constraint" and (c["worst"] is None or c["worst"] > c["max"])
            },
            "objective": r["objective"],
        }
        for law, r in tuned_rows.items()
        if not r["feasible"]
    ]
    ranked = sorted((r["score"], law) for law, r in tuned_rows.items() if r["feasible"])
    if ranked:
        winner = {"law": ranked[0][1], "score": ranked[0][0], "objective": tuned_rows[ranked[0][1]]["objective"]}
        if len(ranked) > 1:
            winner.update(
                {"runner_up": ranked[1][1], "ratio_runner_up_over_winner": ranked[1][0] / max(ranked[0][0], 1e-300)}
            )
        out["winner"] = winner
    return out


def _metric_column(metric: str) -> str:
    return "max_abs_current_error_after_0.05s" if metric == "max_abs_current_error" else metric


def convergence(spec: TuneSpec, history: pa.Table) -> dict[str, list[float | None]]:
    """Per law, the best feasible fitness after each candidate (None before the first feasible)."""
    rows = history.to_pylist()
    out = {}
    for law in spec.laws:
        mine = sorted((r for r in rows if r["law"] == law), key=lambda r: r["candidate"])
        best, curve = math.inf, []
        for r in mine:
            if r["feasible"]:
                best = min(best, float(r["fitness"]))
            curve.append(None if math.isinf(best) else best)
        out[law] = curve
    return out


def budget_ranking(spec: TuneSpec, curves: Mapping[str, list[float | None]]) -> list[dict]:
    """At each checkpoint of the budget, every law's best tuning fitness and the leader."""
    out = []
    for fraction in CHECKPOINTS:
        k = max(1, math.ceil(fraction * spec.budget))
        best = {law: (curve[k - 1] if len(curve) >= k else None) for law, curve in curves.items()}
        finite = {law: v for law, v in best.items() if v is not None}
        leader = min(finite, key=lambda law: finite[law]) if finite else None
        out.append({"candidates": k, "best": best, "leader": leader})
    return out


def figures(spec: TuneSpec, n: int, curves: Mapping, comparison: pa.Table, fig_dir: Path) -> list[Path]:
    """Convergence of the objective, held-out error distributions side by side, error against peak voltage."""
    fig_dir.mkdir(exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for law, curve in curves.items():
        y = np.array([np.nan if v is None else v for v in curve], dtype=float)
        ax.plot(np.arange(1, y.size + 1), y, label=law_label(law))
    ax.set_xlabel("candidates evaluated")
    ax.set_ylabel("best feasible fitness [deg]")
    if all(
        np.all(np.nan_to_num(np.array([np.nan if v is None else v for v in c], float), nan=1.0) > 0)
        for c in curves.values()
    ):
        ax.set_yscale("log")
    ax.set_title(f"CMA-ES convergence ({spec.samples} tuning samples)", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    paths.append(save_figure(fig, fig_dir / "convergence.png", dpi=110))
    rows = comparison.to_pylist()
    groups, labels, peaks = [], [], []
    for law in spec.laws:
        for gain_set in ("paper", "tuned"):
            mine = [r for r in rows if r["law"] == law and r["gain_set"] == gain_set]
            if not mine:
                continue
            e = sample_errors(mine, spec.objective, spec.sweep.horizon, n)
            groups.append(e[np.isfinite(e)])
            labels.append(f"{law}\n{gain_set}")
            peaks.append((law, gain_set, _column(mine, "max_abs_voltage"), e))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(groups)), 3.8))
    ax.boxplot([g if g.size else [np.nan] for g in groups], showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
    if all(g.size and np.all(g > 0) for g in groups):
        ax.set_yscale("log")
    ax.set_ylabel(f"{spec.objective.metric} [deg], worst joint")
    ax.set_title(f"Held-out tracking errors ({spec.held_out_samples} fresh samples)", fontsize=9)
    ax.grid(True, alpha=0.3)
    paths.append(save_figure(fig, fig_dir / "heldout_errors.png", dpi=110))
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for law, gain_set, v, e in peaks:
        ax.plot(v, e, "o" if gain_set == "tuned" else "x", ms=4, alpha=0.7, label=f"{law_label(law)} ({gain_set})")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # decades only: no overlapping labels
    ax.set_xlabel("peak commanded voltage [V]")
    ax.set_ylabel(f"{spec.objective.metric} [deg], worst joint")
    ax.set_xscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6)
    ax.set_title("Held-out error against peak voltage", fontsize=9)
    paths.append(save_figure(fig, fig_dir / "error_vs_peak_voltage.png", dpi=110))
    return paths


def _plain_fact(value: object) -> str:
    return ("yes" if value else "NO") if isinstance(value, bool) else str(value)


def report_text(summary: Mapping, figure_paths: Sequence[Path], out: Path) -> str:
    """report.md: which law wins under which budget and by how much, with the sample counts."""
    spec = summary["spec"]
    held = summary["held_out"]
    lines = [
        f"# Tuning `{spec['name']}`",
        "",
        f"Every law's gains ({', '.join(f'{law}: ' + ', '.join(g) for law, g in spec['gains'].items())}) searched "
        f"by CMA-ES (`cma` {summary['cma']}) with a budget of {spec['budget']} candidates per law, each run on the "
        f"same {spec['samples']} uncertainty samples (seed {spec['seed']}; {', '.join(spec['dimensions']) or 'no uncertainty'}), "
        f"horizon {spec['base'].get('horizon')} s. Objective: {summary['objective']}. "
        f"Drive and sensors: {summary['drive']}.",
        "",
    ]
    if spec["constraints"]:
        lines += [
            "Constraints (a metric's worst value over the samples): "
            + "; ".join(
                f"`{k}` <= {v['max']:g} ({v['mode']}{', weight ' + format(v['weight'], 'g') if v['mode'] == 'penalty' else ''})"
                for k, v in spec["constraints"].items()
            )
            + ". A candidate with a diverged or rejected sample is infeasible.",
            "",
        ]
    lines += [
        "## Tuned gains",
        "",
        "| law | " + " | ".join(summary["gain_names"]) + " | objective | feasible | candidate |",
    ]
    lines.append("|---" * (len(summary["gain_names"]) + 4) + "|")
    for law, best in summary["best"].items():
        if best is None:
            lines.append(
                f"| {law} | "
                + " | ".join("-" for _ in summary["gain_names"])
                + f" | no feasible candidate in {spec['budget']} | 0 | - |"
            )
            continue
        gains = " | ".join(
            number_or_na(best["gains"].get(g), ".5g") if g in best["gains"] else "-" for g in summary["gain_names"]
        )
        lines.append(
            f"| {law} | {gains} | {number_or_na(best['objective'])} | {summary['feasible_candidates'][law]} of {spec['budget']} | "
            f"{best['candidate']} (generation {best['generation']}) |"
        )
    lines += [
        "",
        "Paper's (default) gains: " + ", ".join(f"{k} = {v:.5g}" for k, v in summary["paper_gains"].items()) + ".",
    ]
    lines += [
        "",
        "## Which law wins under which budget (tuning samples)",
        "",
        "Best feasible fitness (the objective plus any penalty, deg) after the first candidates of each law; "
        "a curve still falling at the full budget (figures/convergence.png) means the search has not converged.",
        "",
    ]
    lines += [
        "| candidates per law | " + " | ".join(spec["laws"]) + " | leader |",
        "|---" * (len(spec["laws"]) + 2) + "|",
    ]
    for c in summary["budget_ranking"]:
        lines.append(
            f"| {c['candidates']} | "
            + " | ".join(number_or_na(c["best"][law]) for law in spec["laws"])
            + f" | {c['leader'] or 'none'} |"
        )
    lines += [
        "",
        f"## Held-out comparison ({held['samples']} fresh samples, seed {held['seed']})",
        "",
        "Each row is run on samples it was not tuned on and judged as it was tuned: the objective is the same "
        "statistic over them, the score adds the penalties (the fitness the search minimised), and a row is "
        "feasible only if every sample finishes and every hard constraint holds on every held-out sample.",
        "",
        "| law | gains | samples | failed | feasible | score | objective | mean | median | p90 | worst "
        "| peak voltage (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for law, sets in held["rows"].items():
        for gain_set, r in sets.items():
            e = r["error_deg"]
            lines.append(
                f"| {law} | {gain_set} | {r['samples']} | {r['failed']} | {_plain_fact(r['feasible'])} | "
                f"{number_or_na(r['score'])} | {number_or_na(r['objective'])} | {number_or_na(e['mean'])} | {number_or_na(e['median'])} | {number_or_na(e['p90'])} | "
                f"{number_or_na(e['worst'])} | {number_or_na(r['max_abs_voltage']['median'])} |"
            )
    lines.append("")
    if "winner" in held:
        w = held["winner"]
        text = (
            f"**Winner on the held-out samples: {w['law']}** (score {w['score']:.4g} deg, objective "
            f"{w['objective']:.4g} deg, every hard limit held"
        )
        if "runner_up" in w:
            text += (
                f"; the feasible runner-up {w['runner_up']} scores {w['ratio_runner_up_over_winner']:.3g} times worse"
            )
        lines += [text + f", over {held['samples']} samples, at a budget of {spec['budget']} candidates per law).", ""]
    else:
        lines += ["No tuned law finished every held-out sample within the hard limits: no winner.", ""]
    for bad in held["infeasible"]:
        broken = [
            f"`{metric}` <= {c['max']:g} (worst {number_or_na(c['worst'])}, over it on {100 * c['fraction_over']:.0f} % of the samples)"
            for metric, c in bad["broken"].items()
        ]
        if bad["failed"]:
            broken.insert(0, f"{bad['failed']} samples did not finish")
        lines.append(
            f"- tuned {bad['law']} is infeasible on the held-out samples: {'; '.join(broken)}; its objective "
            f"{number_or_na(bad['objective'])} deg does not count."
        )
    if held["infeasible"]:
        lines.append("")
    for p in held["pairs"]:
        if p["paired_samples"]:
            lines.append(
                f"- tuned {p['a']} has the smaller error in {100 * p['fraction_a_better']:.1f} % of "
                f"{p['paired_samples']} paired held-out samples against tuned {p['b']}; median ratio "
                f"{p['b']}/{p['a']} {p['median_ratio_b_over_a']:.4g}, median difference {p['median_difference_b_minus_a_deg']:.3g} deg."
            )
    if summary["checks"]:
        lines += [
            "",
            "## `rled verify --certify` on the tuned gains",
            "",
            "The paper's assumption and conditions for each tuned gain set, at the scenario's q(0) and over the "
            "joint box and [0, horizon]: a finding is certified only where the interval branch-and-bound reached "
            "its gap within its box budget (`--certify-gap`, `--certify-budget`).",
            "",
        ]
        for law, c in summary["checks"].items():
            lines.append(f"- **{law}**")
            lines += [f"  - {k}: {_plain_fact(v)}" for k, v in c.items()]
    lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.relative_to(out)})" for p in figure_paths]
    t = summary["timing"]
    lines += [
        "",
        "## Run",
        "",
        f"{t['generations_run_now']} generations ({t['candidates_run_now']} candidates) evaluated in this run in "
        f"{t['tune_s']:.1f} s, the held-out comparison in {t['holdout_s']:.1f} s (cluster start-up "
        f"{t['cluster_start_s']:.1f} s, workers' set-up {t['worker_setup_s']:.1f} s). {t['libraries']} compiled "
        f"libraries (one per law; {t['libraries_compiled']} compiled in this run, in {t['prepare_libraries_s']:.1f} s, "
        "before the first candidate) served every candidate: the gains and the plant are run-time inputs.",
        "",
    ]
    return "\n".join(lines)


def write_outputs(
    out: Path,
    spec: TuneSpec,
    n: int,
    history: pa.Table,
    comparison: pa.Table,
    best: Mapping[str, Mapping[str, Any] | None],
    checks: Mapping[str, Mapping[str, Any]],
    timing: Mapping[str, Any],
    command: str,
) -> list[Path]:
    """Every result file, committed into ``out`` whole; the paths as they are in ``out``."""
    import cma

    curves = convergence(spec, history)
    base = spec.sweep.base
    drive = ", ".join(
        f"{k} = {base[k]}"
        for k in ("voltage_limit", "current_limit", "encoder_counts", "current_noise_std", "delay")
        if k in base
    )
    summary = {
        "spec": spec.as_dict(),
        "cma": cma.__version__,
        "objective": spec.objective.describe(),
        "drive": drive or "ideal (no limits, exact sensors)",
        "gain_names": spec.tuned_gains(),
        "paper_gains": {g: v for law in spec.laws for g, v in reference_gains(spec, law).items()},
        "best": {
            law: None
            if row is None
            else {
                "gains": {g.name: float(row[g.name]) for g in spec.gains[law]},
                "objective": float(row["objective"]),
                "fitness": float(row["fitness"]),
                "constraints": {c.metric: float(row[c.metric]) for c in spec.constraints},
                "generation": int(row["generation"]),
                "candidate": int(row["candidate"]),
            }
            for law, row in best.items()
        },
        "feasible_candidates": {
            law: int(sum(1 for r in history.to_pylist() if r["law"] == law and r["feasible"])) for law in spec.laws
        },
        "budget_ranking": budget_ranking(spec, curves),
        "convergence": curves,
        "held_out": held_out_summary(spec, n, comparison),
        "checks": {law: dict(c) for law, c in checks.items()},
        "timing": dict(timing),
        "fitness_tiers": {"constraint": CONSTRAINT_TIER},
    }
    with owned_output(out, command) as staging:
        pq.write_table(history, staging / "history.parquet")
        pq.write_table(comparison, staging / "comparison.parquet")
        (staging / GAINS_DIR).mkdir()
        for law, row in best.items():
            if row is None:
                continue
            values = {g.name: float(row[g.name]) for g in spec.gains[law]}
            header = [
                f"{law} tuned by rled tune {spec.name} (candidate {row['candidate']} of {spec.budget})",
                f"objective {float(row['objective']):.6g} deg: {spec.objective.describe()}",
                "rled verify --gains FILE / rled simulate --gains FILE read it",
            ]
            (staging / GAINS_DIR / f"{law}.toml").write_text(gains_toml(tuned_gains(spec, law, values), header))
        (staging / "summary.json").write_text(json.dumps(_finite(summary), indent=2, allow_nan=False))
        figure_paths = figures(spec, n, curves, comparison, staging / "figures")
        (staging / "report.md").write_text(report_text(summary, figure_paths, staging))
        written = sorted(p.relative_to(staging) for p in staging.rglob("*") if p.is_file())
    return [out / p for p in written]


def _finite(value: object) -> object:
    """Plain JSON values: numpy scalars as Python ones, a non-finite number as None."""
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
