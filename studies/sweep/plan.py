"""The sample plan of a sweep: one parameter set per sample, decided by the spec and its seed alone."""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Iterator

import numpy as np

from .spec import SpecError, SweepSpec

log = logging.getLogger(__name__)


DEFAULT_MAX_SAMPLES = 100_000
"""Samples a sweep may have unless ``--max-samples`` says otherwise (the plan is held in memory
and every sample is a simulation of every law)."""


def plan_size(spec: SweepSpec) -> int:
    """How many samples :func:`sample_plan` gives, computed without drawing or building them."""
    if spec.mode == "grid":
        points = math.prod(len(d.values) for d in spec.dimensions)
        return points if spec.samples is None else min(points, spec.samples)
    if spec.samples is None:
        raise SpecError(f"{spec.name}: a monte_carlo sweep needs sweep.samples (or --samples N)")
    return spec.samples


def check_plan_size(spec: SweepSpec, max_samples: int = DEFAULT_MAX_SAMPLES) -> int:
    """The plan's size, or SpecError (before anything is built) when it exceeds ``max_samples``."""
    if isinstance(max_samples, bool) or not isinstance(max_samples, int) or max_samples < 1:
        raise SpecError(f"--max-samples must be a positive integer, got {max_samples!r}")
    size = plan_size(spec)
    if size > max_samples:
        what = "grid points" if spec.mode == "grid" and spec.samples is None else "samples"
        raise SpecError(f"{spec.name}: {size:,} {what} x {len(spec.laws)} laws exceeds --max-samples {max_samples:,}; "
                        "lower --samples (or the grid's points), or raise --max-samples if you mean it")  # fmt: skip
    return size


def sample_plan(spec: SweepSpec) -> list[dict[str, float]]:
    """Every sample's parameters, in sample order.

    A grid is the Cartesian product of the dimensions in spec order (the last varies fastest);
    ``samples`` given for a grid keeps its first points. Monte Carlo sample ``i`` draws every
    dimension, in spec order, from ``numpy.random.default_rng([seed, i])``: a sample's values do
    not depend on how many samples there are, so ``--samples`` only extends or cuts the plan.
    """
    dims = spec.dimensions
    if spec.mode == "grid":
        total = math.prod(len(d.values) for d in dims)
        product: Iterator[tuple[float, ...]] = itertools.product(*(d.values for d in dims))
        if spec.samples is not None and spec.samples < total:
            log.info("grid of %d points cut to its first %d (--samples)", total, spec.samples)
            product = itertools.islice(product, spec.samples)  # the rest is never built
        return [dict(zip((d.name for d in dims), values)) for values in product]
    if spec.samples is None:
        raise SpecError(f"{spec.name}: a monte_carlo sweep needs sweep.samples (or --samples N)")
    plan = []
    for i in range(spec.samples):
        rng = np.random.default_rng([spec.seed, i])
        plan.append({d.name: d.draw(rng) for d in dims})
    return plan


def batches(n_samples: int, batch_size: int) -> list[tuple[int, int]]:
    """``[start, stop)`` sample ranges of at most ``batch_size`` samples."""
    return [(a, min(a + batch_size, n_samples)) for a in range(0, n_samples, batch_size)]


BATCHES_PER_WORKER = 16
"""Batches per worker of an automatic size: with four, the last batch of a 200-sample sweep on two
workers (~30 s) left one worker idle while the other finished it; sixteen make it a few seconds,
still thousands of times the task overhead (milliseconds), and an interrupted sweep loses less."""


def auto_batch_size(n_samples: int, workers: int) -> int:
    """About :data:`BATCHES_PER_WORKER` batches per worker: small enough to balance the end of the
    sweep across the workers, large against the task overhead."""
    return max(1, -(-n_samples // (BATCHES_PER_WORKER * max(1, workers))))
