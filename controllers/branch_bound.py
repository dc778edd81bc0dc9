"""Branch-and-bound: certified enclosures of the infimum or supremum of a scalar over a box.

A quantity is given by two callables on a box [lo, hi]:

- ``bound(lo, hi)``: a certified lower bound of f over the box (for an infimum; for a supremum an
  upper bound), e.g. from an interval enclosure of ``controllers.intervals``;
- ``probe(x)``: a certified upper bound of f(x) at one point x (for a supremum a lower bound):
  the value of f there, rounded to the inner side.

The infimum then lies in [min over the leaf boxes of ``bound``, min over the probes of ``probe``]:
the outer end holds because the leaves cover the box, the inner end because the infimum is at most
any value. Boxes are split in half along their widest coordinate (relative to the root box),
the box with the worst bound first; a box whose bound is already beyond the best probe is dropped
(it cannot hold a smaller value). The search stops when the relative gap
|inner - outer| / max(|inner|, |outer|) is at most ``gap`` (``certified``), or when ``budget``
boxes have been evaluated (not certified: the result carries the gap reached).

``decide`` answers a sign question (is inf f > 0 over the box?) with the same search, stopping
as soon as the bound proves it or a probe refutes it; a refutation names the box and the point.
"""

from __future__ import annotations

import heapq
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

Bound = Callable[[np.ndarray, np.ndarray], float]
Probe = Callable[[np.ndarray], float]

DEFAULT_GAP = 0.01
DEFAULT_BUDGET = 20000


@dataclass(frozen=True)
class Box:
    """An axis-aligned box lo <= x <= hi."""

    lo: np.ndarray
    hi: np.ndarray

    def as_lists(self) -> list[list[float]]:
        """[[lo_i, hi_i], ...] for reports."""
        return [[float(a), float(b)] for a, b in zip(self.lo, self.hi)]

    @property
    def centre(self) -> np.ndarray:
        """The midpoint."""
        return 0.5 * (self.lo + self.hi)


@dataclass(frozen=True)
class Extremum:
    """A certified enclosure [lower, upper] of inf f or sup f over a box.

    ``sense`` is "inf" or "sup"; for an infimum ``upper`` is the best probe (a value attained,
    the inner end) and ``lower`` the outer end; for a supremum the other way round.
    ``certified`` is True when the relative gap reached ``target_gap``; otherwise the budget ran
    out and ``gap`` says how far it got. ``argbest`` is the point of the best probe and
    ``worst_box`` the leaf whose bound is the outer end.
    """

    sense: str
    lower: float
    upper: float
    gap: float
    target_gap: float
    boxes: int
    certified: bool
    argbest: np.ndarray
    worst_box: Box
    name: str = ""

    @property
    def inner(self) -> float:
        """The attained end (best probe)."""
        return self.upper if self.sense == "inf" else self.lower

    @property
    def outer(self) -> float:
        """The certified end (bound over every leaf)."""
        return self.lower if self.sense == "inf" else self.upper

    @property
    def status(self) -> str:
        """ "certified" or "budget exhausted at gap G"."""
        return "certified" if self.certified else f"budget exhausted at gap {self.gap:.3g}"

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "name": self.name,
            "sense": self.sense,
            "lower": self.lower,
            "upper": self.upper,
            "gap": self.gap,
            "target_gap": self.target_gap,
            "boxes": self.boxes,
            "certified": self.certified,
            "argbest": self.argbest.tolist(),
            "worst_box": self.worst_box.as_lists(),
        }


def relative_gap(inner: float, outer: float) -> float:
    """|inner - outer| / max(|inner|, |outer|); 0 when both are 0, inf when one is infinite."""
    if not (math.isfinite(inner) and math.isfinite(outer)):
        return math.inf
    scale = max(abs(inner), abs(outer))
    return 0.0 if scale == 0 else abs(inner - outer) / scale


@dataclass(order=True)
class _Node:
    key: float
    serial: int
    lo: np.ndarray = field(compare=False)
    hi: np.ndarray = field(compare=False)
    bound: float = field(compare=False)


Chooser = Callable[[np.ndarray, np.ndarray], int]


def _split(
    lo: np.ndarray, hi: np.ndarray, scale: np.ndarray, choose: Chooser | None = None
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    k = int(np.argmax((hi - lo) / scale)) if choose is None else int(choose(lo, hi))
    if not hi[k] > lo[k]:
        k = int(np.argmax((hi - lo) / scale))
    mid = 0.5 * (lo[k] + hi[k])
    left_hi, right_lo = hi.copy(), lo.copy()
    left_hi[k] = mid
    right_lo[k] = mid
    return (lo, left_hi), (right_lo, hi)


def _check_box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(lo, dtype=float).reshape(-1)
    hi = np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(lo > hi):
        raise ValueError(f"a box needs finite lo <= hi of equal length, got lo={lo.tolist()}, hi={hi.tolist()}")
    return lo, hi


def _check_search(sense: str, gap: float, budget: int) -> None:
    """ValueError naming the bad value unless ``sense`` is "inf"/"sup", ``gap`` a positive finite
    relative gap and ``budget`` a positive number of boxes (the arguments both searches share)."""
    if sense not in ("inf", "sup"):
        raise ValueError(f"sense must be 'inf' or 'sup', got {sense!r}")
    if not (gap > 0 and math.isfinite(gap)):
        raise ValueError(f"gap must be a positive relative gap such as 0.01, got {gap!r}")
    if budget < 1:
        raise ValueError(f"budget must be a positive number of boxes, got {budget!r}")


def extremum(
    sense: str,
    bound: Bound,
    probe: Probe,
    lo: np.ndarray,
    hi: np.ndarray,
    gap: float = DEFAULT_GAP,
    budget: int = DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    choose: Chooser | None = None,
) -> Extremum:
    """Certified enclosure of inf (``sense="inf"``) or sup (``"sup"``) of f over [lo, hi]; see the module doc.

    ``choose(lo, hi)`` picks the coordinate to split (default: the widest relative to the root box),
    e.g. by the smear |df/dx_k| (hi_k - lo_k) of an interval Jacobian."""
    _check_search(sense, gap, budget)
    lo, hi = _check_box(lo, hi)
    sign = 1.0 if sense == "inf" else -1.0  # work on g = sign * f, always an infimum
    scale = np.where(hi > lo, hi - lo, 1.0)
    boxes = 0

    def evaluate(a: np.ndarray, b: np.ndarray) -> tuple[float, float, np.ndarray]:
        nonlocal boxes
        boxes += 1
        if progress is not None:
            progress(1)
        c = 0.5 * (a + b)
        return sign * bound(a, b), sign * probe(c), c

    b0, p0, c0 = evaluate(lo, hi)
    best, arg = p0, c0
    heap = [_Node(b0, 0, lo, hi, b0)]
    serial = 1
    while True:
        outer = heap[0].bound if heap else best
        g = relative_gap(best, outer)
        if g <= gap or boxes >= budget or not heap:
            break
        node = heapq.heappop(heap)
        for a, b in _split(node.lo, node.hi, scale, choose):
            if boxes >= budget:
                heapq.heappush(heap, node)  # the unsplit parent still covers this part
                break
            bd, pv, c = evaluate(a, b)
            if pv < best:
                best, arg = pv, c
            if bd <= best:
                heapq.heappush(heap, _Node(bd, serial, a, b, bd))
                serial += 1
        else:
            continue
        break
    # drop leaves that the best probe has overtaken since they were pushed (cannot hold the infimum)
    live = [n for n in heap if n.bound <= best]
    worst = min(live, key=lambda n: n.bound) if live else None
    outer = worst.bound if worst is not None else best
    g = relative_gap(best, outer)
    inner_v, outer_v = sign * best, sign * outer
    low, up = (outer_v, inner_v) if sense == "inf" else (inner_v, outer_v)
    wb = Box(worst.lo, worst.hi) if worst is not None else Box(arg, arg)
    result = Extremum(sense, low, up, g, gap, boxes, bool(g <= gap), arg, wb, name)
    log.info("%s %s: [%.6g, %.6g], gap %.3g after %d boxes (%s)", sense, name, low, up, g, boxes, result.status)
    return result


@dataclass(frozen=True)
class Decision:
    """Whether inf f > 0 over a box: ``holds`` True (proved), False (refuted at ``point`` in ``box``)
    or None (budget spent; ``lower`` is the certified lower bound reached)."""

    holds: bool | None
    lower: float
    boxes: int
    point: np.ndarray | None
    value: float | None
    box: Box | None
    name: str = ""

    @property
    def status(self) -> str:
        """ "certified", "refuted" or "undecided"."""
        return {True: "certified", False: "refuted", None: "undecided"}[self.holds]

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "name": self.name,
            "holds": self.holds,
            "status": self.status,
            "lower": self.lower,
            "boxes": self.boxes,
            "point": None if self.point is None else self.point.tolist(),
            "value_at_point": self.value,
            "box": None if self.box is None else self.box.as_lists(),
        }


def decide(
    bound: Bound,
    probe_upper: Probe,
    lo: np.ndarray,
    hi: np.ndarray,
    budget: int = DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    choose: Chooser | None = None,
) -> Decision:
    """Prove inf f > 0 over [lo, hi] (``bound``: lower bound of f on a box) or refute it with a point
    where ``probe_upper`` (an upper bound of f at the point) is <= 0."""
    lo, hi = _check_box(lo, hi)
    scale = np.where(hi > lo, hi - lo, 1.0)
    boxes = 0
    heap: list[_Node] = []
    serial = 0
    proved = math.inf  # smallest bound among the boxes proved positive

    def visit(a: np.ndarray, b: np.ndarray) -> Decision | None:
        nonlocal boxes, serial, proved
        boxes += 1
        if progress is not None:
            progress(1)
        c = 0.5 * (a + b)
        v = probe_upper(c)
        if v <= 0:
            return Decision(False, bound(a, b), boxes, c, v, Box(a, b), name)
        bd = bound(a, b)
        if bd <= 0:
            heapq.heappush(heap, _Node(bd, serial, a, b, bd))
            serial += 1
        else:
            proved = min(proved, bd)
        return None

    found = visit(lo, hi)
    while found is None and heap and boxes < budget:
        node = heapq.heappop(heap)
        for a, b in _split(node.lo, node.hi, scale, choose):
            found = visit(a, b)
            if found is not None:
                break
    if found is not None:
        log.info("decide %s: refuted at %s in box %s", name, found.point, found.box.as_lists() if found.box else None)
        return found
    if not heap:
        return Decision(True, proved, boxes, None, None, None, name)
    worst = heap[0]
    return Decision(None, worst.bound, boxes, None, None, Box(worst.lo, worst.hi), name)


BatchOracle = Callable[
    [np.ndarray, np.ndarray],
    tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
]
"""(lo, hi) of N boxes -> ((f_lo, f_hi) over each box, (fc_lo, fc_hi) at its midpoint, (g_lo, g_hi) of
the gradient over it), e.g. ``controllers.interval_batch.ScalarBoxes.evaluate``."""

DEFAULT_BATCH = 2048


def batch_extremum(
    sense: str,
    oracle: BatchOracle,
    roots: list[tuple[np.ndarray, np.ndarray]],
    gap: float = DEFAULT_GAP,
    budget: int = DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    batch: int = DEFAULT_BATCH,
    floor: float = -math.inf,
) -> Extremum:
    """Certified enclosure of inf or sup of a scalar f over the union of the ``roots`` boxes, evaluating
    boxes in batches (the module doc's search, with three additions that the gradient enclosure allows):

    - monotonicity: where the gradient enclosure of a coordinate has one sign over a box, the extremum
      sought lies on the face at that end, so the box is replaced by the face (one dimension fewer);
    - splitting along the largest smear sup|df/dx_k| (hi_k - lo_k) instead of the widest coordinate;
    - the ``batch`` boxes with the worst bounds are split per round, and their children evaluated
      in one call of ``oracle``; the live boxes are kept in arrays, not a heap.

    ``floor`` (for a supremum; a ceiling for an infimum) is a value attained elsewhere, e.g. by another
    part of a maximum over a union: boxes that cannot beat it are dropped, the gap is measured from
    max(best probe, floor), and the upper end is at least the floor when the floor was used.
    A coordinate whose root interval is a point (lo = hi) is never split. The probe of a box is its
    midpoint's certified value (lower end for a supremum); the outer end is the worst bound over the
    leaves that could still beat the best probe.
    """
    _check_search(sense, gap, budget)
    if batch < 1:
        raise ValueError(f"batch must be a positive number of boxes, got {batch!r}")
    if not roots:
        raise ValueError("batch_extremum needs at least one root box")
    checked = [_check_box(a, b) for a, b in roots]
    sign = 1.0 if sense == "sup" else -1.0  # work on g = sign * f, always a supremum
    floor = sign * floor if math.isfinite(floor) else -math.inf

    def evaluate(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        (fl, fh), (cl, ch), (gl, gh) = oracle(lo, hi)
        if sign > 0:
            return fh, cl, gl, gh
        return -fl, -ch, -gh, -gl

    n = checked[0][0].size
    scale = np.max([b - a for a, b in checked], axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    best, arg = -math.inf, checked[0][0]
    boxes = 0
    live_lo, live_hi = np.empty((0, n)), np.empty((0, n))
    live_ub, live_sm = np.empty(0), np.empty((0, n))
    pts_lo, pts_hi, pts_ub = np.empty((0, n)), np.empty((0, n)), np.empty(0)  # degenerate leaves
    pend_lo = np.array([a for a, _ in checked])
    pend_hi = np.array([b for _, b in checked])
    pend_ub = np.full(len(checked), math.inf)

    while True:
        if pend_lo.shape[0]:
            room = budget - boxes
            if room <= 0:
                break
            if pend_lo.shape[0] > room:  # evaluate what the budget allows; the rest stays as leaves
                live_lo = np.vstack([live_lo, pend_lo[room:]])
                live_hi = np.vstack([live_hi, pend_hi[room:]])
                live_ub = np.concatenate([live_ub, pend_ub[room:]])
                live_sm = np.vstack([live_sm, pend_hi[room:] - pend_lo[room:]])
                pend_lo, pend_hi, pend_ub = pend_lo[:room], pend_hi[:room], pend_ub[:room]
            ub, probe, gl, gh = evaluate(pend_lo, pend_hi)
            ub = np.minimum(ub, pend_ub)  # a child's bound is never worse than its parent's
            boxes += pend_lo.shape[0]
            if progress is not None:
                progress(int(pend_lo.shape[0]))
            k = int(np.argmax(probe))
            if probe[k] > best:
                best, arg = float(probe[k]), 0.5 * (pend_lo[k] + pend_hi[k])
            thr = max(best, floor)
            width = pend_hi - pend_lo
            keep = ub > thr  # the others cannot hold a larger value than one already attained
            up_face = (gl > 0) & (width > 0)
            down_face = (gh < 0) & (width > 0)
            mono = keep & (up_face | down_face).any(axis=1)
            degenerate = keep & ~mono & ~(width > 0).any(axis=1)
            rest = keep & ~mono & ~degenerate
            with np.errstate(invalid="ignore"):
                mag = np.where(np.isfinite(gl) & np.isfinite(gh), np.maximum(np.abs(gl), np.abs(gh)), math.inf)
                smear = np.where(width > 0, mag * width, 0.0)
            live_lo = np.vstack([live_lo, pend_lo[rest]])
            live_hi = np.vstack([live_hi, pend_hi[rest]])
            live_ub = np.concatenate([live_ub, ub[rest]])
            live_sm = np.vstack([live_sm, smear[rest]])
            pts_lo = np.vstack([pts_lo, pend_lo[degenerate]])
            pts_hi = np.vstack([pts_hi, pend_hi[degenerate]])
            pts_ub = np.concatenate([pts_ub, ub[degenerate]])
            new_lo, new_hi = pend_lo[mono].copy(), pend_hi[mono].copy()
            u, d = up_face[mono], down_face[mono]
            new_lo[u] = new_hi[u]  # the sup lies on the upper face
            new_hi[d] = new_lo[d]  # ... or on the lower one
            pend_lo, pend_hi, pend_ub = new_lo, new_hi, ub[mono]
        thr = max(best, floor)
        alive = live_ub > thr
        if not alive.all():
            live_lo, live_hi, live_ub, live_sm = live_lo[alive], live_hi[alive], live_ub[alive], live_sm[alive]
        outer = max(
            [thr]
            + ([float(live_ub.max())] if live_ub.size else [])
            + ([float(pts_ub.max())] if pts_ub.size else [])
            + ([float(pend_ub.max())] if pend_ub.size else [])
        )
        if relative_gap(thr, outer) <= gap or boxes >= budget or not (live_ub.size or pend_ub.size):
            break
        room = (budget - boxes - pend_lo.shape[0]) // 2
        K = min(batch, max(room, 0), live_ub.size)
        if K <= 0:
            if pend_lo.shape[0]:
                continue
            break
        if K < live_ub.size:
            take = np.zeros(live_ub.size, dtype=bool)
            take[np.argpartition(-live_ub, K - 1)[:K]] = True
        else:
            take = np.ones(live_ub.size, dtype=bool)
        a, b, u_, sm = live_lo[take], live_hi[take], live_ub[take], live_sm[take]
        live_lo, live_hi, live_ub, live_sm = live_lo[~take], live_hi[~take], live_ub[~take], live_sm[~take]
        w = b - a
        cand = np.where(w > 0, sm, -1.0)
        dim = np.argmax(cand, axis=1)
        rows = np.arange(K)
        chosen = cand[rows, dim]
        widest = np.argmax(np.where(w > 0, w / scale, -1.0), axis=1)
        dim = np.where(np.isfinite(chosen) & (chosen > 0), dim, widest)
        mid = 0.5 * (a[rows, dim] + b[rows, dim])
        left_hi, right_lo = b.copy(), a.copy()
        left_hi[rows, dim] = mid
        right_lo[rows, dim] = mid
        pend_lo = np.vstack([pend_lo, a, right_lo])
        pend_hi = np.vstack([pend_hi, left_hi, b])
        pend_ub = np.concatenate([pend_ub, u_, u_])
    leaves_lo = np.vstack([live_lo, pts_lo, pend_lo])
    leaves_hi = np.vstack([live_hi, pts_hi, pend_hi])
    leaves_ub = np.concatenate([live_ub, pts_ub, pend_ub])
    thr = max(best, floor)
    if leaves_ub.size and leaves_ub.max() > thr:
        w_ = int(np.argmax(leaves_ub))
        outer, wb = float(leaves_ub[w_]), Box(leaves_lo[w_], leaves_hi[w_])
    else:
        outer, wb = thr, Box(arg, arg)
    g = relative_gap(thr, outer)
    inner_v, outer_v = sign * best, sign * outer
    low, up = (inner_v, outer_v) if sense == "sup" else (outer_v, inner_v)
    result = Extremum(sense, low, up, g, gap, boxes, bool(g <= gap), np.asarray(arg), wb, name)
    log.info("%s %s: [%.6g, %.6g], gap %.3g after %d boxes (%s)", sense, name, low, up, g, boxes, result.status)
    return result


__all__ = [
    "Box",
    "Decision",
    "Extremum",
    "DEFAULT_BATCH",
    "DEFAULT_BUDGET",
    "DEFAULT_GAP",
    "batch_extremum",
    "decide",
    "extremum",
    "relative_gap",
]
