"""``rled verify``: symbolic checks of the design (11)-(12) and the certification of given gains.

The scenario is the paper's Section IV for the two-link benchmark (q(0) = (-30, -70) deg,
q'(0) = 0, w(0) = 0, I(0) = 0, reference q_d = -90 deg + 52.5 deg (1 - cos 1.26 t), horizon
10 s); other robots get ``studies.scenario.model.default_scenario`` (a sinusoid about the joint-range centres).
All mathematics lives in ``controllers.lyapunov`` and ``controllers.certification``; this module chooses the scenario and
collects the results.

Gain files (``load_gains``): JSON or TOML (by the suffix ``.json`` / ``.toml``), a flat
object/table whose keys are the ``controllers.Gains`` fields ``kappa``, ``gamma`` (gamma
itself, not gamma^2: the paper's gamma^2 = 10 is gamma = 3.1623), ``Gamma`` (list, one entry
per joint), ``sigma``, ``eta`` (3 entries), ``delta_hat0`` (3 entries), ``epsilon`` (optional)
and ``alpha_hat0`` (optional list). Keys left out are taken from ``base`` (the robot's default
gains on the command line).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import controllers, robot_models
from ...controllers import certification as cert
from ...controllers import certified as certified_mod
from ...controllers import lyapunov as ly
from ...controllers import sampling
from ...controllers.gains import Gains
from ...controllers.parameter_schema import Group, names
from ...controllers.reference import DEFAULT_HORIZON
from ...robot_models import Dynamics, SkewSymmetryReport
from ...robot_models import exact_algebra as exact
from ..scenario.model import Scenario, default_scenario

if TYPE_CHECKING:
    from ...controllers import gain_design

log = logging.getLogger(__name__)

GAIN_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Gains))
_REQUIRED_GAIN_KEYS = names(Group.GAIN, optional=False)

I_D0_SOURCE = "I_d(0) from controllers.full(dyn, gains).step at t = 0 with I(0) = 0 (output Itilde = -I_d(0))"


def load_gains(path: str | Path, base: Gains | None = None) -> Gains:
    """Read gains from a JSON or TOML file (keys: the ``Gains`` fields, see the module doc).

    Raises ValueError naming the line of a syntax error, an unknown or missing key, or the
    field that ``Gains`` rejects; FileNotFoundError for a missing file.
    """
    from ..scenario.inputs import read_table

    path = Path(path)
    data = read_table(path, "gain")
    unknown = [key for key in data if key not in GAIN_KEYS]
    if unknown:
        raise ValueError(f"{path}: unknown gain key {unknown[0]!r}; valid keys are {', '.join(GAIN_KEYS)}")
    if base is None:
        missing = [key for key in _REQUIRED_GAIN_KEYS if key not in data]
        if missing:
            raise ValueError(f"{path}: missing gain key(s) {missing}; give them or a base gain set")
        values: dict[str, Any] = dict(data)
    else:
        values = {f: getattr(base, f) for f in GAIN_KEYS}
        values.update(data)
    try:
        return Gains(**values)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


@dataclass(frozen=True, eq=False)
class VerificationReport:
    """Everything ``rled verify`` finds for one robot and gain set (see ``to_json_dict``)."""

    robot_name: str
    n: int
    gains: Gains
    scenario: Scenario
    design: ly.DesignCheck
    skew_sampled: SkewSymmetryReport
    skew_exact: exact.ZeroCheck
    workspace: str
    positivity: ly.Positivity
    gamma_min: ly.GammaMin
    assumption_holds: bool
    assumption_bound: float
    bounds: cert.TrajectoryBounds
    actuator: cert.ActuatorConstants
    initial: cert.InitialValues
    conditions: tuple[cert.Condition, ...]
    Id0: np.ndarray
    Id0_source: str
    notes: tuple[str, ...]
    certificate: certified_mod.Certificate | None = None

    def condition(self, equation: str) -> cert.Condition:
        """The condition (13), (19) or (25) by its equation number."""
        for c in self.conditions:
            if c.equation == equation:
                return c
        raise KeyError(f"no condition ({equation}); have {[c.equation for c in self.conditions]}")

    def to_json_dict(self) -> dict[str, Any]:
        """Plain JSON values; non-finite numbers become None."""
        p, gm, b, a, i = self.positivity, self.gamma_min, self.bounds, self.actuator, self.initial
        out: dict[str, Any] = {
            "robot": self.robot_name,
            "n": self.n,
            "gains": self.gains.as_dict(),
            "scenario": self.scenario.as_dict(),
            "skew_symmetry_max_residual": self.skew_sampled.max_symmetric_part,
            "skew_symmetry_max_quadratic_form": self.skew_sampled.max_quadratic_form,
            "skew_symmetry_relative_residual": self.skew_sampled.relative_residual,
            "skew_symmetry_samples": self.skew_sampled.samples,
            "skew_symmetry_exact": {
                "zero": self.skew_exact.zero,
                "status": self.skew_exact.status,
                "nonzero_entries": [list(e) for e in self.skew_exact.nonzero_entries],
            },
            "printed_Q_differences": list(self.design.differing_blocks),
            "printed_Q_difference_details": [dataclasses.asdict(d) for d in self.design.printed_Q_differences],
            "printed_Q_symmetric": self.design.printed_Q_symmetric,
            "recomputed_Q_closed_form_exact": self.design.closed_form_Q_exact,
            "printed_A_consistent": self.design.printed_A_consistent,
            "printed_C_consistent": self.design.printed_C_consistent,
            "xPC_equals_zT_KN": self.design.PC_identity,
            "xPC_equals_zT": self.design.PC_identity_without_KN,
            "workspace": self.workspace,
            "P_positive_definite": p.P_positive_definite,
            "Q_positive_definite": p.Q_positive_definite,
            "lambda_p": p.lambda_p,
            "lambda_q": p.lambda_q,
            "q_at_lambda_p": p.q_at_lambda_p,
            "q_at_lambda_q": p.q_at_lambda_q,
            "lambda_q_printed_Q": p.lambda_q_printed,
            "gamma": self.gains.gamma,
            "kappa": self.gains.kappa,
            "gamma_min": gm.gamma_min,
            "binding": gm.binding,
            "gamma_min_P": gm.gamma_min_P,
            "gamma_min_Q": gm.gamma_min_Q,
            "assumption_gamma_ge_max_1_kappa": self.assumption_holds,
            "max_1_kappa": self.assumption_bound,
            "sup_norm_B_d": b.sup_norm_B_d,
            "sup_norm_dqd": b.sup_norm_dqd,
            "vartheta": b.vartheta,
            "rho": b.rho,
            "varrho": b.varrho,
            "sup_norm_Phi_a_dot_at_rest": b.sup_norm_Phi_a_dot_at_rest,
            "lambda_r": a.lambda_r,
            "beta": a.beta,
            "mu": a.mu,
            "zeta1": a.zeta1,
            "zeta2": a.zeta2,
            "beta1": a.beta1,
            "mu1": a.mu1,
            "L_a0": i.L_a0,
            "L_a0_KN_weighted": i.L_a0_KN_weighted,
            "V0": i.V0,
            "V0_simplified": i.V0_simplified,
            "x0": i.x0,
            "Id0": self.Id0,
            "Id0_source": self.Id0_source,
            "delta": i.delta,
            "conditions": {
                c.equation: {"lhs": c.lhs, "rhs": c.rhs, "holds": c.holds, "terms": dict(c.terms)}
                for c in self.conditions
            },
            "notes": list(self.notes),
            "certified": None if self.certificate is None else self.certificate.as_dict(),
        }
        return _plain(out)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def verify(
    dynamics: Dynamics,
    gains: Gains | None = None,
    samples: int = sampling.WORKSPACE_SAMPLES,
    horizon: float = DEFAULT_HORIZON,
    time_samples: int = cert.TIME_SAMPLES,
    scenario: Scenario | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    certify: bool = False,
    gap: float = 0.01,
    budget: int = 2000,
    box_progress: Callable[[int], None] | None = None,
) -> VerificationReport:
    """Check the design (11)-(12) symbolically and certify ``gains`` (default: the scenario's) for the
    robot of ``dynamics`` over ``samples`` workspace points.

    ``scenario`` defaults to ``studies.scenario.model.default_scenario(robot, horizon=horizon)`` (Section IV
    for the benchmark); ``horizon`` is used only then. With ``certify`` the report also carries
    ``controllers.certified.certify``: enclosures over the whole joint box and [0, horizon] refined
    to the relative ``gap`` or until ``budget`` boxes per quantity (``box_progress`` is called per box).
    """
    step = progress or (lambda text: log.info("verify: %s", text))
    dyn = dynamics
    robot, n = dyn.robot, dyn.n
    scenario = scenario or default_scenario(robot, horizon=horizon)
    if gains is None:
        gains = scenario.gains
    gains.check_sizes(n, dyn.regressor.m)
    act, nom = robot.actuators, robot.nominal_actuators

    step("design matrices")
    design = ly.check_design(min(n, 3))
    step("skew symmetry")
    lower, upper = robot.position_limits()
    skew_sampled = robot_models.check_skew_symmetry(dyn, samples=samples, seed=seed, lower=lower, upper=upper)
    skew_exact = robot_models.skew_symmetry_exact(dyn)

    step("positivity of P and Q")
    ws = sampling.sample_workspace(dyn, dyn.M, samples, seed)
    M = sampling.mass_matrices(dyn, ws)
    pos = ly.positivity(ws, M, act.KN, gains.Gamma, gains.gamma, gains.kappa)
    gmin = ly.minimal_gamma(M, act.KN, gains.Gamma, gains.kappa)
    holds, _, bound = cert.assumption_gamma(gains)

    step("bounds along the reference")
    reference = scenario.build_reference(n)
    background = _BoundsInBackground(dyn, reference, scenario.horizon, gap, budget) if certify else None
    q0 = np.asarray(scenario.q0, dtype=float)
    dq0 = np.zeros(n) if scenario.dq0 is None else np.asarray(scenario.dq0, dtype=float)
    bounds = cert.trajectory_bounds(dyn, reference, scenario.horizon, samples, time_samples, seed=seed)

    step("Lyapunov functions at t = 0")
    law = controllers.full(dyn, gains)
    qd0, dqd0, ddqd0, dddqd0 = reference(0.0)
    xc0 = law.initial_state(q0, qd0)
    out = law.step(q0, dq0, np.zeros(n), qd0, dqd0, ddqd0, dddqd0, xc0)
    Id0 = np.array(out[2]).ravel()
    Itilde0 = np.array(out[4]).ravel()
    alpha_hat0 = xc0[law.state_slice("alpha_hat")]
    alpha_tilde0 = cert.parameter_error(dyn, alpha_hat0, act)
    x0 = ly.error_state(dq0 - dqd0, np.zeros(n), q0 - qd0)  # w(0) = 0
    M0 = np.array(dyn.M(q0))
    P0 = ly.matrix_P(M0, act.KN, gains.Gamma, gains.gamma, gains.kappa)
    delta = cert.motor_mismatch(act, nom)
    actuator = cert.actuator_constants(
        act.R, act.Ke, act.L, gains.sigma, bounds.rho, bounds.varrho, float(np.linalg.norm(alpha_hat0))
    )
    initial = cert.initial_values(
        P0, x0, alpha_tilde0, Itilde0, act.L, delta, gains.delta_hat0, gains.eta, gains.sigma, act.KN, actuator.zeta2
    )
    common = dict(
        gamma=gains.gamma,
        lambda_q=pos.lambda_q,
        lambda_p=pos.lambda_p,
        sup_B_d=bounds.sup_norm_B_d,
        vartheta=bounds.vartheta,
        sup_dqd=bounds.sup_norm_dqd,
    )
    conditions = (
        cert.stability_condition("13", lyapunov0=initial.L_a0, mu=0.0, **common),
        cert.stability_condition("19", lyapunov0=initial.V0, mu=actuator.mu, **common),
        cert.stability_condition("25", lyapunov0=initial.V0_simplified, mu=actuator.mu1, **common),
    )
    notes = _notes(design, bounds, pos)
    certificate = None
    if certify:
        step("certified bounds (interval branch-and-bound)")
        certificate = certified_mod.certify(
            dyn,
            act.KN,
            gains.Gamma,
            gains.gamma,
            gains.kappa,
            gains.sigma,
            reference,
            scenario.horizon,
            act.R,
            act.Ke,
            act.L,
            float(np.linalg.norm(alpha_hat0)),
            {"13": initial.L_a0, "19": initial.V0, "25": initial.V0_simplified},
            gap=gap,
            budget=budget,
            progress=box_progress,
            bounds=background.result(box_progress) if background is not None else None,
        )
        notes = notes + (
            "certified: enclosures by interval arithmetic with outward rounding (python-flint arb for lambda_p "
            "and lambda_q; batched NumPy interval and affine arithmetic for the eigenvalue levels of M and of "
            "(M, K_N Gamma), proved by interval Cholesky of M - t I and M - t K_N Gamma, and for the suprema "
            "along the reference) and "
            "branch-and-bound over the joint box and t in [0, T]; a level is a lower bound of the true "
            "admissible L_a(0)/V(0) (lower ends of lambda_p, lambda_q, upper ends of the suprema)",
        )
    return VerificationReport(
        robot_name=robot.name,
        n=n,
        gains=gains,
        scenario=scenario,
        design=design,
        skew_sampled=skew_sampled,
        skew_exact=skew_exact,
        workspace=ws.description,
        positivity=pos,
        gamma_min=gmin,
        assumption_holds=holds,
        assumption_bound=bound,
        bounds=bounds,
        actuator=actuator,
        initial=initial,
        conditions=conditions,
        Id0=Id0,
        Id0_source=I_D0_SOURCE,
        notes=notes,
        certificate=certificate,
    )


def certified_findings(report: VerificationReport) -> dict[str, str]:
    """The certificate of ``verify(..., certify=True)`` in words, one entry per finding: P and Q
    positive definite over the joint box (the decisions of ``controllers.certified.certified_positivity``)
    and the conditions (13), (19), (25) (``controllers.certified.admissible_level``), then the budget.

    A finding reads "certified" only when the certificate proves it: a decision that spent its
    budget is "budget ran out", and a condition whose enclosures did not reach the gap is "budget
    ran out" whatever its sound but wider bounds say. ValueError if ``report`` has no certificate.
    """
    cert = report.certificate
    if cert is None:
        raise ValueError("certified_findings needs a report of verify(..., certify=True)")
    pos = cert.positivity
    out: dict[str, str] = {}
    for matrix, d in (("P", pos.P_definite), ("Q", pos.Q_definite)):
        if d.holds is True:
            words = f"certified positive definite ({d.boxes} box{'' if d.boxes == 1 else 'es'})"
        elif d.holds is False:
            at = (
                ""
                if d.point is None
                else " at " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(pos.domain.names, d.point))
            )
            words = f"certified NOT positive definite (fails{at})"
        else:
            words = f"budget ran out after {d.boxes} boxes: undecided (lower bound {d.lower:.4g})"
        out[f"{matrix} > 0 over the joint box"] = words
    short = [e.name for e in cert.enclosures if not e.certified]
    what = {"13": "L_a(0)", "19": "V(0)", "25": "V(0) of (40)"}
    for lv in cert.levels:
        found = f"margin {lv.margin:.4g}, level {lv.level:.4g}, {what.get(lv.equation, 'V(0)')} = {lv.value:.4g}"
        if not lv.certified:
            words = f"budget ran out before the gap {cert.gap:g}: not certified (bounds so far: {found})"
        elif lv.inside:
            words = f"holds with certified bounds ({found})"
        else:
            words = f"fails with certified bounds ({found})"
        out[f"({lv.equation})"] = words
    out["certificate"] = (
        f"gap {cert.gap:g}, budget {cert.budget} boxes per enclosure: "
        + ("every enclosure reached the gap" if cert.certified else "budget ran out for " + ", ".join(short))
        + f"; {cert.boxes} boxes in {cert.seconds:.1f} s"
    )
    return out


class _BoundsInBackground:
    """``controllers.certified.certified_bounds`` in a forked child process, on the second core, while
    the parent samples and certifies the positivity (they do not depend on each other); computed
    inline where ``fork`` is not available. ``result`` forwards the child's box counts to the progress
    callback and returns its ``CertifiedBounds`` (or raises its exception)."""

    def __init__(self, dynamics: Dynamics, reference: Any, horizon: float, gap: float, budget: int) -> None:
        import multiprocessing as mp

        self._args = (dynamics, reference, horizon, gap, budget)
        self._proc: Any = None
        if "fork" not in mp.get_all_start_methods():
            return
        ctx = mp.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)
        args = self._args

        def work() -> None:
            pending = [0]

            def progress(k: int) -> None:
                pending[0] += k
                if pending[0] >= 1000:
                    send.send(("progress", pending[0]))
                    pending[0] = 0

            try:
                bounds = certified_mod.certified_bounds(*args, progress=progress)
                send.send(("progress", pending[0]))
                send.send(("done", bounds))
            except BaseException as exc:  # handed to the parent, which raises it
                send.send(("error", exc))
            finally:
                send.close()

        self._proc = ctx.Process(target=work, name="rled-certified-bounds", daemon=True)
        self._proc.start()
        send.close()

    def result(self, progress: Callable[[int], None] | None) -> certified_mod.CertifiedBounds:
        """The bounds (waiting for the child if it still runs)."""
        if self._proc is None:
            return certified_mod.certified_bounds(*self._args, progress=progress)
        try:
            while True:
                try:
                    kind, value = self._recv.recv()
                except EOFError:
                    raise RuntimeError(
                        "certified bounds: the worker process ended without a result (killed?); rerun, "
                        "or check the memory of the machine"
                    ) from None
                if kind == "progress":
                    if progress is not None and value:
                        progress(int(value))
                elif kind == "done":
                    return value
                else:
                    raise value
        finally:
            self._proc.join(timeout=5)


def initial_data(dynamics: Dynamics, gains: Gains, scenario: Scenario, zeta2: float) -> gain_design.InitialData:
    """What L_a(0), V(0) need besides kappa, gamma, Gamma, sigma, from the law's own step at t = 0
    (I_d(0) of (6) with w(0) = 0 gives Phi_a alpha_hat(0) = I_d(0) + gamma^2 kappa Gamma q~(0))."""
    from ...controllers import gain_design

    dyn, n = dynamics, dynamics.n
    act, nom = dyn.robot.actuators, dyn.robot.nominal_actuators
    reference = scenario.build_reference(n)
    q0 = np.asarray(scenario.q0, dtype=float)
    dq0 = np.zeros(n) if scenario.dq0 is None else np.asarray(scenario.dq0, dtype=float)
    law = controllers.full(dyn, gains)
    qd0, dqd0, ddqd0, dddqd0 = reference(0.0)
    xc0 = law.initial_state(q0, qd0)
    out = law.step(q0, dq0, np.zeros(n), qd0, dqd0, ddqd0, dddqd0, xc0)
    Id0 = np.array(out[2]).ravel()
    q_err0 = q0 - qd0
    alpha_hat0 = xc0[law.state_slice("alpha_hat")]
    return gain_design.InitialData(
        q_err0=q_err0,
        dq_err0=dq0 - dqd0,
        M0=np.array(dyn.M(q0)),
        phi_alpha0=Id0 + gains.gamma**2 * gains.kappa * gains.Gamma * q_err0,
        alpha_tilde0=cert.parameter_error(dyn, alpha_hat0, act),
        L=np.asarray(act.L, float),
        delta=cert.motor_mismatch(act, nom),
        delta_hat0=np.asarray(gains.delta_hat0, float),
        eta=np.asarray(gains.eta, float),
        zeta2=float(zeta2),
    )


def design_gains(
    dynamics: Dynamics,
    scenario: Scenario,
    base: Gains | None = None,
    gap: float = 0.01,
    budget: int = 2000,
    maxiter: int = 60,
    box: gain_design.GainBox | None = None,
    box_progress: Callable[[int], None] | None = None,
) -> gain_design.DesignResult:
    """``controllers.gain_design.design`` for a robot and scenario: certified suprema once, the search,
    the certificate of the best gains."""
    from ...controllers import gain_design

    dyn, n = dynamics, dynamics.n
    base = base or scenario.gains
    act = dyn.robot.actuators
    reference = scenario.build_reference(n)
    bounds = certified_mod.certified_bounds(dyn, reference, scenario.horizon, gap, budget, box_progress)
    law = controllers.full(dyn, base)
    alpha_hat0 = law.initial_state(np.asarray(scenario.q0, float), reference(0.0)[0])[law.state_slice("alpha_hat")]
    norm_a = float(np.linalg.norm(alpha_hat0))
    zeta2 = float(np.max(np.abs(act.L))) * bounds.varrho.upper * norm_a
    data = initial_data(dyn, base, scenario, zeta2)
    return gain_design.design(
        dyn,
        bounds,
        data,
        base,
        act.KN,
        act.R,
        act.Ke,
        act.L,
        norm_a,
        reference,
        scenario.horizon,
        box=box,
        maxiter=maxiter,
        gap=gap,
        budget=budget,
        progress=box_progress,
    )


def _notes(design: ly.DesignCheck, bounds: cert.TrajectoryBounds, pos: ly.Positivity) -> tuple[str, ...]:
    notes = []
    for d in design.printed_Q_differences:
        notes.append(f"printed {d.block} = {d.printed} but 1/2 (PA + A^T P) gives {d.recomputed}")
    if design.PC_identity and not design.PC_identity_without_KN:
        notes.append(
            "x^T P C = z^T K_N, not z^T as (30), (32), (35) use: the adaptation (8) cancels "
            "z^T K_N Phi_a alpha~ only if L_a weights alpha~ by K_Na (see L_a0_KN_weighted), and (35) "
            "needs 3 ||K_N|| instead of 3"
        )
    if not design.printed_A_consistent:
        notes.append("the printed A differs from -d(x')/dx of (7), (10)")
    if bounds.sup_norm_Phi_a_dot_at_rest > 0:
        notes.append(
            "||Phi_a_dot|| <= varrho ||q'|| cannot hold at q' = 0 (sup ||Phi_a_dot(q' = 0)|| = "
            f"{bounds.sup_norm_Phi_a_dot_at_rest:.4g}); varrho bounds the part proportional to q' only, "
            "so (25) is evaluated optimistically"
        )
    notes.append("zeta_2 uses ||alpha_hat_ak(0)||; (13), (19), (25) are evaluated at t = 0 over sampled suprema")
    if pos.lambda_p <= 0:
        notes.append("P is not positive definite: sqrt(2 V / lambda_p) is undefined, the right sides are infinite")
    return tuple(notes)


__all__ = [
    "GAIN_KEYS",
    "I_D0_SOURCE",
    "VerificationReport",
    "certified_findings",
    "design_gains",
    "initial_data",
    "load_gains",
    "verify",
]
