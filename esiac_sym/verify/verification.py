"""Verification stage: verify a design on its scenarios, along the simulated trajectories.

For each scenario of ``Design(scenarios=[...])`` (:mod:`esiac_sym.verify.scenario`):
simulate the learning iterations (:mod:`esiac_sym.verify.simulate`), then at every
sample of every cycle

* the ISS certificate: ``dV/dt`` of eq. ``general`` with the plant's true
  ``Delta b`` against the bound of the theorem's proof (``-|z|^2 + |e_Delta|^2 / 2``
  for Sec. 3 and Cases 1, 2; ``-|z|^2 + |e_Delta|^2`` for Case 3; plus the
  boundary layer's term), margin ``bound - dV/dt``; and, independently of eq.
  ``general``, ``dV/dt`` by the chain rule through the simulated plant
  (``dV/dx xdot + dV/dtau``): their difference checks that the plant's
  uncertainty enters as the certificate assumes;
* per iteration: ``J``, ``delta_hat`` against the true parameters, tracking
  error norms, control effort and chattering (sign changes of ``w = Bt' P z``
  and total variation of ``u``, both on the sample grid; a sign change of
  ``w_i`` counts when ``w_i`` goes from below ``-floor_i`` to above ``floor_i``
  or back, ``floor_i = max(SWITCH_RTOL max |w_i|, ROUNDOFF_FLOOR)`` over the run,
  so that round-off around ``z = 0`` is not counted as chattering).

Two probes explain what the run shows: the cost of one cycle at the initial
estimate, at the true parameters and at a different vector with the same
``||Delta||_F`` (eq. ``case2`` sees ``delta_hat`` only through that norm), and
an integration-accuracy probe (half step, or tolerances / 100). With ``sil``,
the same loop runs with the compiled C controller and MES (:mod:`esiac_sym.verify.targets.sil`).

The plant is the scenario's (:mod:`esiac_sym.verify.plants.model_plant`): the design model, a
System of the same robot (every run integrates it), or a MuJoCo model, whose
run (:mod:`esiac_sym.verify.targets.mujoco`) is compared with the scenario's
sampled run.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from ..numbers import ROUNDOFF_FLOOR, round_sig
from ..errors import DesignError, EsiacError
from ..synthesis.lie import LinearizationOptions, sample_domain
from .closed_loop import build_closed_loop, scenario_design
from .plants.mujoco import MuJoCoPlant
from .plants.model_plant import plant_info
from .scenario import CheckResult, Scenario
from .simulate import SimulationResult, Simulator

__all__ = ["ScenarioMetrics", "ScenarioReport", "VerificationResult", "compute_metrics", "verify_scenario",
           "verify_scenarios", "check_scenarios", "identifiability"]

#: A sign change of w_i counts only beyond this fraction of max |w_i| over the run (and ROUNDOFF_FLOOR): below it,
#: w is round-off around z = 0, whose sign is another machine's rounding.
SWITCH_RTOL = 1e-9

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScenarioMetrics:
    """Per-iteration (length N) and per-sample (N x S) measures of one run."""

    tau: np.ndarray = field(repr=False)
    J: np.ndarray
    J_sampled: np.ndarray = field(repr=False)
    effort: np.ndarray = field(repr=False)
    delta_hat: np.ndarray = field(repr=False)
    delta_true: np.ndarray = field(repr=False)
    estimate_error: np.ndarray = field(repr=False)
    iss_margin: Optional[np.ndarray] = field(repr=False)
    iss_scale: Optional[np.ndarray] = field(repr=False)
    iss_worst_per_iteration: np.ndarray = field(repr=False)
    vdot_consistency: float
    max_output_error: np.ndarray = field(repr=False)
    rms_output_error: np.ndarray = field(repr=False)
    z_l2: np.ndarray = field(repr=False)
    u_max: np.ndarray = field(repr=False)
    u_total_variation: np.ndarray = field(repr=False)
    w_switch_rate: np.ndarray = field(repr=False)
    domain_exit_fraction: float
    xi: np.ndarray = field(repr=False)
    xi_ref: np.ndarray = field(repr=False)
    delta_true_samples: np.ndarray = field(repr=False)
    #: N x p x S: the control ``u`` at every sample
    u: Optional[np.ndarray] = field(default=None, repr=False)
    #: N x m x S: the output tracking error ``y - y_d`` at every sample
    output_error: Optional[np.ndarray] = field(default=None, repr=False)
    #: with a true plant (``Scenario(plant=System)``): the largest ``|Delta b - Delta_eff L|`` over the run, relative
    #: to the largest ``|Delta b|``, the share of the true difference the declared structure does not model (the
    #: ISS bound takes that rest as a further input); None without a true plant
    unmodelled_fraction: Optional[float] = None

    def cost_change_percent(self, window: int = 10) -> Optional[float]:
        """``100 (mean of J over the last window iterations - J_0) / J_0``: negative when learning lowered J."""
        J = np.asarray(self.J, dtype=float)
        if J.size == 0 or not np.isfinite(J[0]) or J[0] == 0:
            return None
        return float(100.0 * (np.mean(J[-window:]) - J[0]) / J[0])

    def estimate_error_change_percent(self) -> Optional[float]:
        """``100 (|delta_hat - Delta| last - first) / first``; None without parameters or a zero first error."""
        e = np.asarray(self.estimate_error, dtype=float)
        if e.size == 0 or np.asarray(self.delta_hat).shape[-1] == 0 or not np.isfinite(e[0]) or e[0] == 0:
            return None
        return float(100.0 * (e[-1] - e[0]) / e[0])

    @property
    def iss_worst_margin(self) -> Optional[float]:
        return None if self.iss_margin is None or self.iss_margin.size == 0 else float(np.min(self.iss_margin))

    def per_iteration(self) -> dict:
        """The per-iteration series, JSON-ready."""
        def lst(a):
            return [float(v) for v in np.asarray(a).ravel()]

        return {
            "J": lst(self.J), "J_sampled_trapezoid": lst(self.J_sampled), "effort_int_u2": lst(self.effort),
            "delta_hat": np.asarray(self.delta_hat).tolist(),
            "delta_true_cycle_mean": np.asarray(self.delta_true).tolist(),
            "estimate_error": lst(self.estimate_error), "iss_worst_margin": lst(self.iss_worst_per_iteration),
            "max_output_error": lst(self.max_output_error), "rms_output_error": lst(self.rms_output_error),
            "z_l2": lst(self.z_l2), "u_max": lst(self.u_max), "u_total_variation_per_s": lst(self.u_total_variation),
            "w_sign_changes_per_s": lst(self.w_switch_rate),
        }


def _trapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.sum(0.5 * (y[..., 1:] + y[..., :-1]) * np.diff(t), axis=-1)


def compute_metrics(result, sim: SimulationResult) -> ScenarioMetrics:
    """Evaluate the ISS certificate and the tracking measures at every sample of ``sim``."""
    N, n, S = sim.X.shape
    tau, cl = sim.tau, sim.closed_loop
    npar = cl.n_params
    if N == 0:
        e = np.zeros(0)
        return ScenarioMetrics(tau, e, e, e, np.zeros((0, npar)), np.zeros((0, npar)), e, np.zeros((0, S)),
                               np.zeros((0, S)), e, float("nan"), e, e, e, e, e, e, 0.0, np.zeros((0, n, S)),
                               np.zeros((0, n, S)), np.zeros((0, npar, S)))
    cols = N * S
    Xf = sim.X.transpose(1, 0, 2).reshape(n, cols)
    taus = np.tile(tau, N)[None, :]
    dhs = np.repeat(sim.delta_hat, S, axis=0).T
    t0s = np.repeat(np.arange(N) * cl.t_f, S)[None, :]
    out = cl.probe.map(cols)(Xf, taus, dhs.reshape(npar, cols), t0s)
    names = cl.probe.name_out()
    o = {nm: np.array(v).reshape(-1, N, S) for nm, v in zip(names, out)}
    vdot, bound, chain = o["vdot"][0], o["bound"][0], o["vdot_chain"][0]
    margin = bound - vdot
    scale = np.maximum(1.0, np.maximum(np.abs(vdot), np.abs(bound)))
    consistency = float(np.max(np.abs(vdot - chain) / np.maximum(1.0, np.abs(vdot))))
    e = o["e"]
    e_inf = np.max(np.abs(e), axis=0)
    dtrue = o["delta"]
    dtrue_cycle = (_trapz(dtrue, tau) / cl.t_f).T if npar else np.zeros((N, 0))
    est = np.linalg.norm(sim.delta_hat - dtrue_cycle, axis=1) if npar else np.zeros(N)
    u = o["u"]
    w = o["w"]
    # signs beyond the floor only: round-off around z = 0 flips signs from machine to machine
    floor = np.maximum(SWITCH_RTOL * np.max(np.abs(w), axis=(1, 2)), ROUNDOFF_FLOOR) if w.size else np.zeros(0)
    sw = np.where(np.abs(w) > floor[:, None, None], np.sign(w), 0.0)
    switches = np.zeros(N)
    for i in range(w.shape[0]):
        for k in range(N):
            s = sw[i, k][sw[i, k] != 0]
            switches[k] += np.count_nonzero(s[1:] != s[:-1])
    lo, up = (np.asarray(b)[:, None, None] for b in result.system.domain)
    X = sim.X.transpose(1, 0, 2)
    exits = float(np.mean(np.any((X < lo) | (X > up), axis=0)))
    ref = np.array(result.reference.generator.map(S)(tau[None, :]))
    idx, off = [], 0
    for r in result.linearization.relative_degree:
        idx.extend(range(off, off + r))
        off += r + 1
    xi_ref = np.broadcast_to(ref[idx][None], (N, n, S))
    return ScenarioMetrics(
        tau=tau, J=sim.J, J_sampled=_trapz(o["F"][0], tau), effort=sim.effort,
        delta_hat=sim.delta_hat, delta_true=dtrue_cycle, estimate_error=est,
        iss_margin=margin, iss_scale=scale, iss_worst_per_iteration=np.min(margin, axis=1),
        vdot_consistency=consistency,
        max_output_error=np.max(e_inf, axis=1), rms_output_error=np.sqrt(_trapz(np.sum(e ** 2, axis=0), tau) / cl.t_f),
        z_l2=np.sqrt(_trapz(np.sum(o["z"] ** 2, axis=0), tau)),
        u_max=np.max(np.max(np.abs(u), axis=0), axis=1),
        u_total_variation=np.sum(np.sum(np.abs(np.diff(u, axis=2)), axis=0), axis=1) / cl.t_f,
        w_switch_rate=switches / cl.t_f, domain_exit_fraction=exits,
        xi=o["z"].transpose(1, 0, 2) + xi_ref, xi_ref=xi_ref,
        delta_true_samples=dtrue.transpose(1, 0, 2),
        u=u.transpose(1, 0, 2), output_error=e.transpose(1, 0, 2),
        unmodelled_fraction=_unmodelled(o, cl),
    )


def _unmodelled(o, cl) -> Optional[float]:
    if cl.true_plant is None:
        return None
    db = float(np.max(np.linalg.norm(o["delta_b"], axis=0)))
    # a plant equal to the design model up to rounding differs by round-off only: nothing to model
    return round_sig(float(np.max(o["unmodelled"][0])) / db, 2) if db > 1e-9 else 0.0


def identifiability(result, samples: int = 64) -> Tuple[bool, float]:
    """Does ``u`` depend on ``delta_hat`` only through ``||Delta^||_F``? ``(True/False, max |u1 - u2|)``.

    Compares the controller at random states for ``delta_hat`` and a different
    vector with the same Frobenius norm of the ``Delta`` matrix (eq. ``case2``
    uses ``||Delta^||`` only; eq. ``case1`` uses ``delta_hat`` itself).
    """
    c = result.controller
    npar = c.n_params
    if npar < 2 and c.structure != "scalar":
        return False, float("nan")
    lo, up = result.system.domain
    X = sample_domain(lo, up, LinearizationOptions(random_points=samples, grid_points=1, max_corners=1, seed=3))
    X = X[:, -samples:]
    rng = np.random.default_rng(5)
    yd = rng.standard_normal((result.reference.size, X.shape[1]))
    d1 = rng.standard_normal(npar)
    d2 = d1[::-1].copy() if npar > 1 else -d1
    if np.allclose(d1, d2):
        d2 = -d1
    n1 = float(np.linalg.norm(np.array(c.delta_matrix(d1))))
    n2 = float(np.linalg.norm(np.array(c.delta_matrix(d2))))
    d2 = d2 * (n1 / n2) if n2 > 0 else d2
    F = c.controller.map(X.shape[1])
    u1 = np.array(F(X, yd, np.tile(d1[:, None], (1, X.shape[1]))))
    u2 = np.array(F(X, yd, np.tile(d2[:, None], (1, X.shape[1]))))
    diff = float(np.max(np.abs(u1 - u2)))
    return bool(diff <= 1e-9 * max(1.0, float(np.max(np.abs(u1))))), diff


@dataclass(frozen=True)
class ScenarioReport:
    """Everything verified about one scenario."""

    scenario: Scenario = field(repr=False)
    design: Any = field(repr=False)
    simulation: SimulationResult = field(repr=False)
    metrics: ScenarioMetrics = field(repr=False)
    criteria: Tuple[CheckResult, ...]
    claims: Tuple[Tuple[Any, CheckResult], ...] = field(repr=False)
    landscape: Tuple[Tuple[str, Tuple[float, ...], Optional[float], Optional[float]], ...] = ()
    identifiable: Optional[Tuple[bool, float]] = None
    accuracy: Optional[dict] = None
    sil: Any = None
    stall: Optional[dict] = None
    #: the sampled run (:mod:`esiac_sym.verify.targets.sampled`), None when off or without a runtime
    sampled: Any = None
    #: the estimator analysis of the scenario (:mod:`esiac_sym.tuning`), added by the runner
    analysis: Any = None
    #: the scenario's plant when it is not the design model (:class:`esiac_sym.verify.plants.model_plant.PlantInfo`)
    plant: Any = None
    #: the MuJoCo run against the sampled run (:class:`esiac_sym.verify.targets.mujoco.MuJoCoComparison`)
    mujoco: Any = None

    @property
    def passed(self) -> bool:
        """No fault, every criterion, the SIL and sampled runs' checks, a MuJoCo run that completed (its agreement
        in ``J`` is reported, not judged)."""
        return self.simulation.fault is None and all(c.passed is not False for c in self.criteria) and \
            (self.sil is None or self.sil.passed) and (self.sampled is None or self.sampled.passed) and \
            (self.mujoco is None or self.mujoco.passed)

    @property
    def name(self) -> str:
        return self.scenario.name


@dataclass(frozen=True)
class VerificationResult:
    """The verification of a design on all its scenarios: data only (``.passed``; tables and files: the report stage).

    Returned by :func:`esiac_sym.verify_design`. ``.passed``: every scenario
    passed (no fault, every criterion, the SIL, sampled and MuJoCo runs' checks).

    Parameters
    ----------
    model : str
        The model's name.
    design : DesignResult
        The design verified.
    scenarios : tuple of ScenarioReport
        One report per scenario, in order
        (:class:`~esiac_sym.verify.verification.ScenarioReport`: the simulation,
        its metrics, the criteria and claims evaluated, the SIL and sampled runs).
    out_dir : str, optional
        The report folder, when :func:`esiac_sym.verify_design` wrote one.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> vr = es.verify_design(res, sil=None, write=False, iterations=3, probes=False, analysis=False)
    >>> vr.model, vr.passed, vr.out_dir
    ('pendulum', True, None)
    >>> [(c.name, c.passed) for c in vr.scenarios[0].criteria]
    [('ISS certificate along the trajectory', True), ('learning did not make J worse', True)]
    """

    model: str
    design: Any = field(repr=False)
    scenarios: Tuple[ScenarioReport, ...] = ()
    out_dir: Optional[str] = None

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.scenarios)


def _refined(result, scenario: Scenario, sim: Simulator) -> Tuple[Optional[Simulator], str]:
    """A second integrator for the accuracy probe: half the fixed step, or tolerances / 100."""
    info = sim.info
    try:
        if info.step is not None:  # a few cycles: CasADi's virtual machine, not a compile of its own
            return (Simulator(result, scenario, step=info.step / 2, jit=False),
                    f"step halved to {info.step / 2:.3g} s")
        sp = scenario.integrator
        return (Simulator(result, scenario, rtol=sp.rtol / 100, atol=sp.atol / 100),
                f"tolerances / 100 (rtol {sp.rtol / 100:g}, atol {sp.atol / 100:g})")
    except EsiacError as exc:
        return None, f"failed: {exc}"


def _landscape(sim: Simulator, ref: Optional[Simulator], result):
    """J of cycle 0 at the initial estimate, the true parameters and an equal-norm other direction."""
    cl = sim.cl
    if cl.n_params == 0:
        return ()
    d0 = np.asarray(sim.initial_delta_hat(), dtype=float)
    dt = np.array(cl.delta_true(0.0)).ravel()
    alt = dt[::-1].copy()
    if np.allclose(alt, dt):
        alt = -dt
    n1 = float(np.linalg.norm(np.array(result.controller.delta_matrix(dt))))
    n2 = float(np.linalg.norm(np.array(result.controller.delta_matrix(alt))))
    if n2 > 0:  # the ratio of two norms (BLAS) rounded, so that the cycle run gets the same input on every machine
        alt = alt * round_sig(n1 / n2, 12)
    rows = []
    for label, d in (("initial estimate", d0), ("true parameters at t = 0", dt), ("same norm, other direction", alt)):
        vals = []
        for s in (sim, ref):
            try:
                vals.append(None if s is None else s.cycle(0, d)[1])
            except EsiacError:
                vals.append(None)
        rows.append((label, tuple(float(v) for v in d), vals[0], vals[1]))
    return tuple(rows)


def _accuracy(ref: Optional[Simulator], how: str, simres: SimulationResult, metrics: ScenarioMetrics) -> Optional[dict]:
    """Re-run the first, the last and the most chattering iteration with the refined integrator."""
    if simres.iterations == 0:
        return None
    if ref is None:
        return {"reference": how}
    its = sorted({0, simres.iterations - 1, int(np.argmax(metrics.w_switch_rate))})
    worst_J, worst_X = 0.0, 0.0
    try:
        for k in its:
            X, J, _ = ref.cycle(k, simres.delta_hat[k])
            worst_J = max(worst_J, abs(J - simres.J[k]) / max(abs(J), 1e-300))
            worst_X = max(worst_X, float(np.max(np.abs(X - simres.X[k]))))
    except EsiacError as exc:
        return {"reference": how, "detail": f"failed: {exc}"}
    return {"reference": how, "iterations": its, "J_relative_difference": worst_J, "X_max_abs_difference": worst_X}


def _stall_probe(result, scenario: Scenario, sim: Simulator) -> Optional[dict]:
    """Exact sign: one cycle by CVODES at the true parameters (the loop slides). Does it stop, and how fast?"""
    if not sim.cl.exact_sign or sim.cl.n_params == 0:
        return None
    sc = dataclasses.replace(scenario, integrator=dataclasses.replace(scenario.integrator, method="cvodes"))
    dt = np.array(sim.cl.delta_true(0.0)).ravel()
    t0 = time.perf_counter()
    try:
        J = Simulator(result, sc).cycle(0, dt)[1]
        out = {"outcome": "completed", "J": J}
    except EsiacError as exc:
        out = {"outcome": "stopped", "message": str(exc)}
    out.update({"method": "cvodes", "delta_hat": dt.tolist(), "max_num_steps_per_sample": sc.integrator.max_num_steps,
                "wall_s": time.perf_counter() - t0})
    return out




def check_scenarios(result, scenarios: Optional[Sequence[Scenario]] = None,
                    mujoco: bool = False) -> Tuple[Scenario, ...]:
    """Check every scenario against the design without simulating; returns the scenarios.

    The list (not empty, :class:`~esiac_sym.verify.scenario.Scenario` objects,
    unique names), then per scenario its ``variant`` design and its closed loop
    (:func:`esiac_sym.verify.closed_loop.build_closed_loop`: the sizes of
    ``x0`` and ``delta``, ``delta`` a function of ``t`` only, ``delta_b``,
    ``delta_f`` and ``eta`` of the right size and arguments, a symbolic
    reference, ``x0="reference"`` reachable); with ``mujoco``, each
    ``MuJoCoPlant`` loaded and checked against the design (the file, its joints,
    its dynamics at rest). Cheap next to one simulated cycle: :func:`esiac_sym.workflow.stages.run_model_file` runs it before writing
    anything, :func:`verify_scenarios` before simulating the first.

    Raises
    ------
    DesignError
        The first problem found, naming the scenario and the quantity.
    """
    scen = tuple(result.spec.scenarios if scenarios is None else scenarios)
    if not scen:
        raise DesignError(f"{result.name}: the design declares no scenarios; add es.Design(scenarios=[...])")
    for s in scen:
        if not isinstance(s, Scenario):
            raise DesignError(f"{result.name}: scenarios must be es.Scenario, got {type(s).__name__}")
    names = [s.name for s in scen]
    if len(set(names)) != len(names):
        raise DesignError(f"{result.name}: scenario names must be unique, got {names}")
    for s in scen:
        build_closed_loop(scenario_design(result, s), s)
    if mujoco:
        from .plants.mujoco import load

        for s in scen:
            if isinstance(s.plant, MuJoCoPlant):
                try:
                    load(s.plant, scenario_design(result, s))
                except EsiacError as exc:
                    raise type(exc)(f"scenario {s.name}: {exc}") from None
    return scen


def verify_scenario(result, scenario: Scenario, progress: Optional[bool] = None, sil=None,
                    probes: bool = True, iterations: Optional[int] = None, first: bool = True,
                    sampled: bool = False, mujoco: bool = True) -> ScenarioReport:
    """Simulate and check one scenario (see the module docstring).

    ``iterations`` overrides the scenario's (a shorter run for tests). ``sil``
    (None: never) is how to build the compiled C when the scenario asks for
    software in the loop (``Scenario.sil``, default: ``first``, the design's
    first scenario). ``sampled``: also the sampled run of the compiled runtime
    (:mod:`esiac_sym.verify.targets.sampled`) unless ``Scenario.sample_period`` is False.
    ``mujoco``: a scenario whose plant is a MuJoCo model runs its sampled run and
    its MuJoCo run (:func:`esiac_sym.verify.targets.mujoco.run_mujoco`) whatever ``sampled``.
    """
    design = scenario_design(result, scenario)
    sim = Simulator(design, scenario)
    simres = sim.run(iterations, progress)
    metrics = compute_metrics(design, simres)
    criteria = tuple(c.evaluate(metrics) for c in scenario.criteria)
    claims = tuple((cl, cl.check.evaluate(metrics)) for cl in scenario.claims)
    land, acc, stall = (), None, None
    if probes:
        ref, how = _refined(design, scenario, sim)
        land = _landscape(sim, ref, design)
        acc = _accuracy(ref, how, simres, metrics)
        if scenario.kind in ("nominal", "faithful"):
            stall = _stall_probe(design, scenario, sim)
    ident = identifiability(design) if design.controller.n_params > 1 else None
    sil_res = None
    if sil is not None and (first if scenario.sil is None else scenario.sil):
        from .targets.sil import run_sil

        # a variant is another design: its C is generated afresh, not read from the design's folder
        how = sil
        if scenario.variant and isinstance(sil, str) and sil != "auto":
            how = True if scenario.sil else "auto"
        sil_res = run_sil(design, scenario, simres, how)
    sampled_res = mj = None
    on_mujoco = mujoco and isinstance(scenario.plant, MuJoCoPlant)
    if (sampled or on_mujoco) and scenario.sample_period is not False:
        from .targets.sampled import run_sampled

        sampled_res = run_sampled(design, scenario, simres, iterations=iterations, keep_samples=on_mujoco)
    if on_mujoco and sampled_res is not None:
        from .targets.mujoco import run_mujoco

        mj = run_mujoco(design, scenario, sampled_res, iterations=iterations)
        sampled_res = dataclasses.replace(sampled_res, X=None, U=None)  # the states served the comparison
    rep = ScenarioReport(scenario=scenario, design=design, simulation=simres, metrics=metrics, criteria=criteria,
                         claims=claims, landscape=land, identifiable=ident, accuracy=acc, sil=sil_res,
                         stall=stall, sampled=sampled_res, plant=plant_info(design, scenario), mujoco=mj)
    _log.info("scenario %s: %s", scenario.name, "passed" if rep.passed else "FAILED")
    return rep


def verify_scenarios(result, sil=None, scenarios: Optional[Sequence[Scenario]] = None,
                     progress: Optional[bool] = None, iterations: Optional[int] = None,
                     probes: bool = True, sampled: Optional[bool] = None, mujoco: bool = True) -> VerificationResult:
    """Verify ``result`` on its scenarios; return the data (nothing is written).

    The parameters, the result and the errors are those of
    :func:`esiac_sym.verify_design` (the public call), which runs this and then
    has the report stage write the report (:func:`esiac_sym.report.write.write_report`).
    With ``mujoco``, the MuJoCo models of the scenarios are loaded and checked
    against the design before the first scenario runs.
    """
    scen = check_scenarios(result, scenarios, mujoco=mujoco)
    if sil is False:
        sil = None
    if sampled is None:  # with the compiled C in the loop (SIL on), the runtime runs sampled too
        sampled = sil is not None
    reports = tuple(verify_scenario(result, s, progress=progress, sil=sil, probes=probes, iterations=iterations,
                                    first=i == 0, sampled=sampled, mujoco=mujoco) for i, s in enumerate(scen))
    return VerificationResult(model=result.name, design=result, scenarios=reports)
