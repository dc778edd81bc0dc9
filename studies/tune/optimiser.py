"""The optimiser wiring: CMA-ES (the ``cma`` package) over one law's gains, seeded and replayable.

Why CMA-ES: the objective is a few continuous gains (3-5), is deterministic but rugged (a statistic
over samples, with tiers for failed samples and broken constraints), costs seconds per
candidate, and its candidates should come in batches that a Dask cluster evaluates side by side.
CMA-ES is rank-based (the tiers and penalties need only order the candidates), invariant to a
monotone rescaling of the objective, needs no gradient, proposes a whole generation at once,
and with ``cma``'s ``BoundTransform`` keeps every candidate inside the box. Its only random
input is the ``randn`` it is given: here a ``numpy.random.Generator`` seeded by the spec, so a
run is a function of the seed and the fitness values, and a resumed run replays its stored
generations (:meth:`GainSearch.replay`) to reach the same state bit for bit. Every law of a tuning
draws from the same stream (``tuning.SEARCH_STREAM``: common random numbers), so two laws with the
same landscape make the same search. Optuna (TPE or its
CMA sampler) would serve too, but it is built around trials stored in a database and suggested
one by one; ``cma`` is one small package on numpy whose ask/tell generations are the cluster's rounds.

The search runs in normalised coordinates: each gain's range mapped onto [0, 1], logarithmically
where the spec says ``scale = "log"``; ``sigma0`` is a fraction of that unit width.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from .tuning_spec import GainRange

log = logging.getLogger(__name__)


def default_popsize(dimension: int) -> int:
    """CMA-ES's default population size, 4 + floor(3 ln d)."""
    return 4 + int(3 * math.log(max(dimension, 1)))


class GainSearch:
    """CMA-ES over the gains ``ranges`` of one law, started at ``start`` (gain values, clipped)."""

    def __init__(
        self,
        ranges: Sequence[GainRange],
        start: Mapping[str, float],
        *,
        sigma0: float,
        popsize: int | None,
        seed: Sequence[int],
    ) -> None:
        import cma

        self.ranges = tuple(ranges)
        self.names = tuple(g.name for g in self.ranges)
        self.popsize = popsize or default_popsize(len(self.ranges))
        self._rng = np.random.default_rng(list(seed))
        x0 = [g.to_unit(g.start if g.start is not None else start[g.name]) for g in self.ranges]
        options = {
            "bounds": [0.0, 1.0],
            "popsize": self.popsize,
            "seed": math.nan,  # cma leaves numpy's global generator alone ...
            "randn": self._randn,  # ... and draws from this one alone
            "verbose": -10,  # no output, no signals file read from the working directory
            "verb_log": 0,  # no outcmaes/ files
            "verb_disp": 0,
            "tolflatfitness": 10**9,  # the budget decides when to stop, never a termination criterion
        }
        self._es = cma.CMAEvolutionStrategy(x0, sigma0, options)
        self._asked: list[np.ndarray] | None = None
        self.generation = 0

    def _randn(self, lam: int, n: int) -> np.ndarray:
        return self._rng.standard_normal((lam, n))

    def gains_of(self, x: Sequence[float] | np.ndarray) -> dict[str, float]:
        """The gain values at normalised coordinates ``x``."""
        return {g.name: g.from_unit(u) for g, u in zip(self.ranges, x, strict=True)}

    def ask(self) -> list[dict[str, float]]:
        """The next generation's ``popsize`` candidates as gain values (ask once per tell)."""
        if self._asked is not None:
            raise RuntimeError("GainSearch.ask called twice without tell; tell the previous generation first")
        self._asked = [np.asarray(x, dtype=float) for x in self._es.ask()]
        return [self.gains_of(x) for x in self._asked]

    def tell(self, fitness: Sequence[float]) -> None:
        """The fitness of every candidate of the last :meth:`ask`, in its order (lower is better)."""
        if self._asked is None:
            raise RuntimeError("GainSearch.tell without ask")
        if len(fitness) != len(self._asked):
            raise ValueError(f"tell got {len(fitness)} fitness values for {len(self._asked)} candidates")
        values = [float(f) for f in fitness]
        if not all(math.isfinite(f) for f in values):
            raise ValueError(f"fitness values must be finite (failed candidates have a tier), got {values}")
        self._es.tell(self._asked, values)
        self._asked = None
        self.generation += 1

    def replay(self, candidates: Sequence[Mapping[str, float]], fitness: Sequence[float]) -> None:
        """Ask, check that the generation equals the stored ``candidates`` (the first ones of it for a
        final, partial generation) and, if it was whole, tell the stored ``fitness``: a resumed
        search reaches the state of the interrupted one. ValueError if the candidates differ
        (another cma version or platform wrote them)."""
        asked = self.ask()
        for i, stored in enumerate(candidates):
            if any(asked[i][k] != float(stored[k]) for k in self.names):
                raise ValueError(
                    f"--resume: generation {self.generation} candidate {i} differs from the stored one "
                    f"({asked[i]} now, {dict(stored)} stored): the state was written by another cma, numpy or "
                    "rled tune (before every law shared one random stream); start a new tuning in another --out"
                )
        if len(candidates) == len(asked):
            self.tell(fitness)
        else:
            self._asked = None  # a partial generation is the last one: nothing to tell
