"""Workspace sampling and batched evaluation of CasADi functions over stacks of samples."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..robot_models import Dynamics

WORKSPACE_SAMPLES = 721
"""Default number of workspace samples of a sampled supremum (``rled verify --samples``): 721 grid
points on one joint, a 27 x 27 grid on two (:func:`sample_workspace`)."""


def _joints_in(expr: ca.SX, q: ca.SX) -> list[int]:
    return [i for i in range(q.shape[0]) if ca.depends_on(expr, q[i])]


@dataclass(frozen=True, eq=False)
class Workspace:
    """Configurations q (S x n) covering the joints a quantity depends on, with ``description``."""

    q: np.ndarray
    joints: tuple[int, ...]
    description: str

    @property
    def size(self) -> int:
        """Number of configurations."""
        return int(self.q.shape[0])


def sample_workspace(
    dynamics: Dynamics, expression: Callable[[ca.SX], ca.SX], samples: int = WORKSPACE_SAMPLES, seed: int = 0
) -> Workspace:
    """Configurations within ``robot.position_limits()`` for ``expression(q)``.

    Only the joints the expression depends on are varied: one joint, a grid of ``samples``
    points; two joints, a ceil(sqrt(samples))^2 grid; more, ``samples`` uniform random draws.
    The others sit at 0 clipped into their limits.
    """
    if samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    n = dynamics.n
    lower, upper = dynamics.robot.position_limits()
    q_sym = ca.SX.sym("q", n)
    joints = _joints_in(ca.SX(expression(q_sym)), q_sym)
    base = np.clip(np.zeros(n), lower, upper)
    names = dynamics.robot.joint_names
    if not joints:
        return Workspace(base[None, :], (), "one configuration (no dependence on q)")
    if len(joints) == 1:
        j = joints[0]
        qs = np.repeat(base[None, :], samples, axis=0)
        qs[:, j] = np.linspace(lower[j], upper[j], samples)
        text = f"grid of {samples} points over {names[j]} in [{lower[j]:.4g}, {upper[j]:.4g}]"
        return Workspace(qs, (j,), text)
    if len(joints) == 2:
        k = max(2, math.ceil(math.sqrt(samples)))
        a, b = joints
        ga, gb = np.meshgrid(np.linspace(lower[a], upper[a], k), np.linspace(lower[b], upper[b], k), indexing="ij")
        qs = np.repeat(base[None, :], k * k, axis=0)
        qs[:, a], qs[:, b] = ga.ravel(), gb.ravel()
        return Workspace(qs, (a, b), f"{k} x {k} grid over {names[a]}, {names[b]} within the joint limits")
    rng = np.random.default_rng(seed)
    qs = np.repeat(base[None, :], samples, axis=0)
    qs[:, joints] = rng.uniform(lower[joints], upper[joints], (samples, len(joints)))
    return Workspace(qs, tuple(joints), f"{samples} uniform random configurations within the joint limits")


_MAPPED: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}


def evaluate_batch_outputs(fn: ca.Function, *columns: np.ndarray) -> list[np.ndarray]:
    """Evaluate fn on S stacked inputs (each S x k); every output as S x rows x cols."""
    S = columns[0].shape[0]
    key = (id(fn), S)
    if key not in _MAPPED or _MAPPED[key][0] is not fn:
        if len(_MAPPED) > 64:
            _MAPPED.clear()
        _MAPPED[key] = (fn, fn.map(S))
    outs = _MAPPED[key][1](*[np.asarray(c, float).T for c in columns])
    outs = outs if isinstance(outs, (tuple, list)) else [outs]
    return [
        np.asarray(o.full()).reshape(fn.size1_out(k), S, fn.size2_out(k)).transpose(1, 0, 2) for k, o in enumerate(outs)
    ]


def evaluate_batch(fn: ca.Function, *columns: np.ndarray) -> np.ndarray:
    """The first output of ``evaluate_batch_outputs``."""
    return evaluate_batch_outputs(fn, *columns)[0]


def mass_matrices(dynamics: Dynamics, workspace: Workspace) -> np.ndarray:
    """M(q) = D(q) + J at every configuration, S x n x n."""
    return evaluate_batch(dynamics.M, workspace.q)
