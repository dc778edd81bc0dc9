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
    if sense not in ("inf", "sup"):
        raise ValueError(f"sense must be 'inf' or 'sup', got {sense!r}")
    if not (gap > 0 and math.isfinite(gap)):
        raise ValueError(f"gap must be a positive relative gap such as 0.01, got {gap!r}")
    if budget < 1:
        raise ValueError(f"budget must be a positive number of boxes, got {budget!r}")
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

DEFAULT_BATCH = 256


def batch_extremum(
    sense: str,
    oracle: BatchOracle,
    roots: list[tuple[np.ndarray, np.ndarray]],
    gap: float = DEFAULT_GAP,
    budget: int = DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    batch: int = DEFAULT_BATCH,
) -> Extremum:
    """Certified enclosure of inf or sup of a scalar f over the union of the ``roots`` boxes, evaluating
    boxes in batches (the module doc's search, with three additions that the gradient enclosure allows):

    - monotonicity: where the gradient enclosure of a coordinate has one sign over a box, the extremum
      sought lies on the face at that end, so the box is replaced by the face (one dimension fewer);
    - splitting along the largest smear sup|df/dx_k| (hi_k - lo_k) instead of the widest coordinate;
    - up to ``batch`` boxes with the worst bounds are split per round, and their children evaluated
      in one call of ``oracle``.

    A coordinate whose root interval is a point (lo = hi) is never split. The probe of a box is its
    midpoint's certified value (lower end for a supremum); the outer end is the worst bound over the
    leaves that could still beat the best probe.
    """
    if sense not in ("inf", "sup"):
        raise ValueError(f"sense must be 'inf' or 'sup', got {sense!r}")
    if not (gap > 0 and math.isfinite(gap)):
        raise ValueError(f"gap must be a positive relative gap such as 0.01, got {gap!r}")
    if budget < 1:
        raise ValueError(f"budget must be a positive number of boxes, got {budget!r}")
    if batch < 1:
        raise ValueError(f"batch must be a positive number of boxes, got {batch!r}")
    if not roots:
        raise ValueError("batch_extremum needs at least one root box")
    checked = [_check_box(a, b) for a, b in roots]
    sign = 1.0 if sense == "sup" else -1.0  # work on g = sign * f, always a supremum

    def evaluate(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        (fl, fh), (cl, ch), (gl, gh) = oracle(lo, hi)
        if sign > 0:
            return fh, cl, gl, gh
        return -fl, -ch, -gh, -gl

    scale = np.max([b - a for a, b in checked], axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    best, arg = -math.inf, checked[0][0]
    boxes = 0
    serial = 0
    heap: list[tuple[float, int, np.ndarray, np.ndarray, np.ndarray]] = []  # (-bound, serial, lo, hi, smear)
    points: list[tuple[float, np.ndarray, np.ndarray]] = []  # degenerate leaves (bound, lo, hi)
    pend_lo = np.array([a for a, _ in checked])
    pend_hi = np.array([b for _, b in checked])
    pend_ub = np.full(len(checked), math.inf)

    def outer_end() -> float:
        cands = [best]
        if heap:
            cands.append(-heap[0][0])
        if points:
            cands.append(max(p[0] for p in points))
        if pend_ub.size:
            cands.append(float(np.max(pend_ub)))
        return max(cands)

    while True:
        if pend_lo.shape[0]:
            room = budget - boxes
            if room <= 0:
                break
            if pend_lo.shape[0] > room:  # evaluate what the budget allows; the rest stays as leaves
                for a, b, u in zip(pend_lo[room:], pend_hi[room:], pend_ub[room:]):
                    heapq.heappush(heap, (-float(u), serial, a, b, b - a))
                    serial += 1
                pend_lo, pend_hi, pend_ub = pend_lo[:room], pend_hi[:room], pend_ub[:room]
            ub, probe, gl, gh = evaluate(pend_lo, pend_hi)
            ub = np.minimum(ub, pend_ub)  # a child's bound is never worse than its parent's
            boxes += pend_lo.shape[0]
            if progress is not None:
                progress(int(pend_lo.shape[0]))
            k = int(np.argmax(probe))
            if probe[k] > best:
                best, arg = float(probe[k]), 0.5 * (pend_lo[k] + pend_hi[k])
            width = pend_hi - pend_lo
            up_face = (gl > 0) & (width > 0)
            down_face = (gh < 0) & (width > 0)
            next_lo, next_hi, next_ub = [], [], []
            smear = np.where(np.isfinite(gl) & np.isfinite(gh), np.maximum(np.abs(gl), np.abs(gh)), math.inf) * width
            for j in range(pend_lo.shape[0]):
                u = float(ub[j])
                if not u > best:
                    continue  # cannot hold a larger value than one already attained
                a, b = pend_lo[j], pend_hi[j]
                if up_face[j].any() or down_face[j].any():
                    a, b = a.copy(), b.copy()
                    a[up_face[j]] = b[up_face[j]]
                    b[down_face[j]] = a[down_face[j]]
                    next_lo.append(a)
                    next_hi.append(b)
                    next_ub.append(u)
                elif not (b > a).any():
                    points.append((u, a, b))
                else:
                    heapq.heappush(heap, (-u, serial, a, b, smear[j]))
                    serial += 1
            n_dim = pend_lo.shape[1]
            pend_lo = np.array(next_lo).reshape(-1, n_dim)
            pend_hi = np.array(next_hi).reshape(-1, n_dim)
            pend_ub = np.array(next_ub)
        g = relative_gap(best, outer_end())
        if g <= gap or boxes >= budget or not (heap or pend_lo.shape[0]):
            break
        room = (budget - boxes - pend_lo.shape[0]) // 2
        kids_lo, kids_hi, kids_ub = [pend_lo], [pend_hi], [pend_ub]
        for _ in range(min(batch, max(room, 0))):
            if not heap:
                break
            nu, _, a, b, sm = heapq.heappop(heap)
            w = b - a
            cand = np.where(w > 0, sm, -1.0)
            d = int(np.argmax(cand))
            if not (np.isfinite(cand[d]) and cand[d] > 0):
                d = int(np.argmax(np.where(w > 0, w / scale, -1.0)))
            mid = 0.5 * (a[d] + b[d])
            left_hi, right_lo = b.copy(), a.copy()
            left_hi[d] = mid
            right_lo[d] = mid
            kids_lo.append(np.array([a, right_lo]))
            kids_hi.append(np.array([left_hi, b]))
            kids_ub.append(np.array([-nu, -nu]))
        pend_lo, pend_hi, pend_ub = np.concatenate(kids_lo), np.concatenate(kids_hi), np.concatenate(kids_ub)
        if not pend_lo.shape[0]:
            break
    leaves = [(-h[0], h[2], h[3]) for h in heap] + points
    leaves += [(float(u), a, b) for u, a, b in zip(pend_ub, pend_lo, pend_hi)]
    live = [leaf for leaf in leaves if leaf[0] > best]
    if live:
        worst = max(live, key=lambda leaf: leaf[0])
        outer, wb = worst[0], Box(worst[1], worst[2])
    else:
        outer, wb = best, Box(arg, arg)
    g = relative_gap(best, outer)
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
