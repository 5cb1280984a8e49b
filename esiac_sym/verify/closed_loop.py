"""The closed loop of a scenario: the plant with its true uncertainty and the design's controller.

Eq. ``model`` with ``Delta f = g(x) A(x)^+ Delta b`` (the matched uncertainty
of eq. ``model_un``; ``[0; Delta b]`` for the manipulator) or the scenario's
``Delta f``, driven by ``u = u_n + u_r`` (eq. ``full``), as CasADi functions
of the state, the time in the cycle ``tau``, the estimate and the cycle's
start ``t0 = k t_f``. The plant is the design model, the scenario's true plant
(``Scenario(plant=System)``, :func:`esiac_sym.verify.plants.model_plant.true_plant`) or a
campaign sample's (:class:`SampleInputs`); its matched uncertainty uses its own
decoupling matrix. Used by :mod:`esiac_sym.verify.simulate` (integration),
:mod:`esiac_sym.verify.verification` (the ISS check at the samples) and
:mod:`esiac_sym.verify.targets.sil` (the plant around the compiled controller).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import DesignError, EsiacError, SimulationError
from ..numbers import round_sig
from ..synthesis.lie import LinearizationOptions, sample_domain
from ..synthesis.pipeline import design as run_design
from .plants.memo import OwnedCache
from .plants.model_plant import true_plant
from .scenario import Scenario

__all__ = ["ClosedLoop", "SampleInputs", "build_closed_loop", "spectral_radius", "scenario_design"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosedLoop:
    """The closed loop of one scenario as CasADi functions of ``(x, tau, delta_hat, t0)``.

    ``tau`` is the time in the cycle, ``t0 = k t_f`` the cycle's start; the
    uncertainty sees ``t0 + tau`` (``time="global"``) or ``tau``. ``probe``
    gives, per sample, ``z, u, w = Bt' P z, V, vdot`` (eq. ``general`` with the
    true ``Delta b``), ``vdot_chain`` (``dV/dx xdot + dV/dtau``, computed from
    the plant independently of eq. ``general``), the ISS ``bound``, the true
    parameters ``delta``, ``delta_b``, the cost integrand ``F`` and the output
    error ``e = y - y_d``.
    """

    dae: dict = field(repr=False)
    rhs: ca.Function = field(repr=False)
    plant: ca.Function = field(repr=False)
    jac: ca.Function = field(repr=False)
    probe: ca.Function = field(repr=False)
    delta_true: ca.Function = field(repr=False)
    x0: Tuple[float, ...]
    x0_source: str
    t_f: float
    n_params: int
    exact_sign: bool
    injection: str
    #: ``(x, tau, delta_hat, t0) -> (F, G, s, F_cost, u_c, U)`` with ``xdot = F + G sign(s)`` and
    #: ``u = u_c + U sign(s)`` exactly, for a law that switches with the exact sign; None otherwise.
    switched: Optional[ca.Function] = field(default=None, repr=False)
    #: Entries appended to every function's ``delta_hat`` input (:class:`SampleInputs`): 0 outside campaigns.
    n_extra: int = 0
    #: ``(x, tau, t0) -> delta_f``: the true uncertainty in state coordinates (n), as the plant adds it (campaign
    #: inputs: ``delta_hat`` last, as ``plant``)
    uncertainty: Optional[ca.Function] = field(default=None, repr=False)
    #: ``x -> g(x)`` of the plant integrated (n x p; ``(x, delta_hat)`` with campaign inputs)
    input_matrix: Optional[ca.Function] = field(default=None, repr=False)
    #: the System integrated instead of the design model (``Scenario(plant=...)`` or a campaign's); None: the design
    true_plant: Optional[object] = field(default=None, repr=False)


@dataclass(frozen=True)
class SampleInputs:
    """What a robustness campaign varies per sample, as inputs of the closed loop (no rebuild per sample).

    Every function of the :class:`ClosedLoop` then takes ``[delta_hat; theta; v]`` where it took
    ``delta_hat``: ``theta`` are the symbols of the true plant's parameters and of the uncertainty
    family, ``v`` (``n`` entries, when ``noise``) the measurement noise added to the state the
    controller and the cost see (the plant integrates the true state).

    ``system`` is the true plant (its ``f`` and ``g`` in its own ``x`` and ``theta``; None: the
    scenario's, :func:`esiac_sym.verify.plants.model_plant.true_plant`); its matched uncertainty is
    ``g A^+ Delta b`` with its own decoupling matrix.
    ``delta`` (``t -> SX`` in ``t`` and ``theta``; None: the scenario's) replaces the scenario's
    true ``Delta``.
    """

    theta: ca.SX = field(repr=False)
    system: object = field(default=None, repr=False)
    delta: Optional[object] = field(default=None, repr=False)
    noise: bool = False


def _fn(nm, ins, outs, names_in, names_out):
    return ca.Function(nm, ins, outs, names_in, names_out)


def _as_sx(value, size: int, what: str) -> ca.SX:
    try:
        v = value if isinstance(value, ca.SX) else ca.SX(ca.DM(np.asarray(value, dtype=float)))
    except (TypeError, ValueError, NotImplementedError, RuntimeError):
        raise DesignError(f"{what} must return an SX (or numbers), got {type(value).__name__}") from None
    if v.numel() != size:
        raise DesignError(f"{what} must have {size} entries, got {v.size1()} x {v.size2()}")
    return ca.reshape(v, size, 1)


def _only(expr: ca.SX, args: Sequence[ca.SX], what: str, allowed: str) -> ca.SX:
    """``expr`` if it depends on the symbols of ``args`` only; else a DesignError naming the others."""
    known = [a for arg in args for a in ca.symvar(arg)]
    extra = [str(v) for v in ca.symvar(expr) if not any(ca.is_equal(v, a) for a in known)]
    if extra:
        raise DesignError(f"{what} uses {', '.join(extra)}, but may depend on {allowed} only")
    return expr


def _call(user, args, size, what, allowed):
    try:
        out = user(*args)
    except Exception as exc:  # noqa: BLE001 - user code
        raise DesignError(f"{what} raised {type(exc).__name__}: {exc}") from None
    return _only(_as_sx(out, size, what), args, what, allowed)


def _initial_state(result, scenario: Scenario) -> Tuple[np.ndarray, str]:
    system, n = result.system, result.system.n
    if not isinstance(scenario.x0, str):
        x0 = np.asarray(scenario.x0, dtype=float)
        if x0.size != n:
            raise DesignError(f"scenario {scenario.name}: x0 has {x0.size} entries but the state has n = {n}")
        return x0, "given"
    gen = result.reference.generator
    if gen is None:
        raise DesignError(f"scenario {scenario.name}: x0='reference' needs a symbolic reference; give x0")
    yd0 = np.array(gen(0.0)).ravel()
    target, off = [], 0
    for r in result.linearization.relative_degree:
        target.extend(yd0[off:off + r])
        off += r + 1
    target = np.array(target)
    xi = result.linearization.xi
    if np.allclose(np.array(xi(target)).ravel(), target, atol=1e-13, rtol=0):
        return target, "reference (xi(x0) = y_d(0), ..., z(0) = 0)"
    xs = ca.SX.sym("x", n)
    rf = ca.rootfinder("x0", "newton", ca.Function("g", [xs], [xi(xs) - target]), {"error_on_fail": False})
    x0 = np.array(rf(0.5 * (np.array(system.domain[0]) + np.array(system.domain[1])))).ravel()
    res = float(np.max(np.abs(np.array(xi(x0)).ravel() - target)))
    if not np.isfinite(res) or res > 1e-9:
        raise DesignError(f"scenario {scenario.name}: no x0 with xi(x0) = reference at t = 0 (residual {res:.3g}); "
                          "give x0")
    return x0, "reference (xi(x0) = y_d(0), ..., z(0) = 0)"


def _true_delta_b(result, scenario, x, t, dtrue) -> Tuple[ca.SX, str]:
    m = result.system.m
    where = f"scenario {scenario.name}"
    if scenario.delta_b is not None:
        return (_call(scenario.delta_b, (x, t), m, f"{where}: delta_b(x, t)", "the state x and the time t"),
                "delta_b(x, t) of the scenario")
    c = result.controller
    unc = result.spec.uncertainty
    if c.case == "nominal":
        return ca.SX.zeros(m, 1), "none (nominal design, Delta b = 0)"
    if c.case == "parameters":
        raise DesignError(f"{where}: with PhysicalParameters the uncertainty is the model at the true parameters "
                          "delta, or the plant itself; there is no modelled Delta b to add on top of a plant (vary "
                          "delta, or give delta_b)")
    D = c.delta_matrix(dtrue)
    if c.case == "case1":
        return D, "Delta b = Delta(t) (eq. case1)"
    if c.case == "case3":
        if scenario.eta is None:
            raise DesignError(f"{where}: Case 3 needs eta(t) (eq. affine) or delta_b")
        eta = _call(scenario.eta, (t,), m, f"{where}: eta(t)", "the time t")
        return ca.mtimes(D, unc.Q + eta), "Delta b = Delta(t) (Q(x) + eta(t)) (eq. affine)"
    L = unc.L
    if L.shape != (m, 1):
        raise DesignError(f"{where}: L is {L.size1()} x {L.size2()}, so Delta b = Delta L is undefined; give delta_b")
    return ca.mtimes(D, L), "Delta b = Delta(t) L(x), L of the design (as eq. robot_case2 with L = G)"


def _actual_delta_b(result, f: ca.SX, g: ca.SX, x: ca.SX, u: ca.SX) -> ca.SX:
    """``Delta b`` of a true plant ``xdot = f + g u`` in the design's normal form: ``y^(r)`` of the plant minus the
    design's ``b(x) + A(x) u`` (Lie derivatives along the plant, the design's outputs and relative degrees).

    With it, eq. ``general`` (``dV/dt = -|z|^2 + 2 w' (Delta b - rho)``) is the true plant's ``dV/dt``, equal to
    the chain rule along the integrated loop, whatever the difference: masses, inertias, Coriolis terms."""
    b_true, A_true = _normal_form(result, f, g, x)
    lin = result.linearization
    return b_true + ca.mtimes(A_true, u) - lin.b_expr - ca.mtimes(lin.A_expr, u)


def _structured_part(result, scenario, db: ca.SX, t) -> Tuple[ca.SX, ca.SX]:
    """``(Delta_eff, rest)``: the parameters of the declared structure closest to ``db`` (least squares, the
    least-norm one where the structure has more parameters than ``db`` entries) and ``db - Delta_eff L``, what
    that structure does not model. Case 1: ``Delta_eff = db``, nothing left; nominal: all of ``db`` is left."""
    c = result.controller
    m, npar = result.system.m, c.n_params
    if c.case == "nominal" or npar == 0:
        return ca.SX.zeros(npar, 1), db
    th = ca.SX.sym("theta_fit", npar)
    D = c.delta_matrix(th)
    unc = result.spec.uncertainty
    if c.case == "case1":
        return db, ca.SX.zeros(m, 1)
    if c.case == "case3":
        v = unc.Q if scenario.eta is None else unc.Q + _call(scenario.eta, (t,), m, "eta(t)", "the time t")
    else:
        v = unc.L
    if v.shape != (m, 1):  # a matrix L: the structure's action is not a vector; the fit takes it as given
        return ca.SX.zeros(npar, 1), db
    # m x npar: D(theta) v is linear in theta for the named structures (a custom one: linearized at 0; the rest
    # below is exact for whatever fit this gives, so the bound holds either way)
    M = ca.substitute(ca.jacobian(ca.mtimes(D, v), th), th, ca.SX.zeros(npar, 1))
    reg = 1e-12 * (1 + ca.sumsqr(M))
    if npar <= m:
        fit = ca.solve(ca.mtimes(M.T, M) + reg * ca.SX.eye(npar), ca.mtimes(M.T, db))
    else:
        fit = ca.mtimes(M.T, ca.solve(ca.mtimes(M, M.T) + reg * ca.SX.eye(m), db))
    return fit, db - ca.mtimes(c.delta_matrix(fit), v)


def _normal_form(result, f: ca.SX, g: ca.SX, x: ca.SX) -> Tuple[ca.SX, ca.SX]:
    """``(b(x), A(x))`` of a plant ``(f, g)`` with the design's outputs and relative degrees (Lie derivatives):
    ``y^(r) = b + A u``."""
    h, b_rows, a_rows = result.system.h, [], []
    for i, r in enumerate(result.linearization.relative_degree):
        phi = h[i]
        for _ in range(r - 1):
            phi = ca.jtimes(phi, x, f)
        grad = ca.jacobian(phi, x)
        b_rows.append(ca.mtimes(grad, f))
        a_rows.append(ca.mtimes(grad, g))
    return ca.vertcat(*b_rows), ca.vertcat(*a_rows)


def build_closed_loop(result, scenario: Scenario, sample: Optional[SampleInputs] = None) -> ClosedLoop:
    """The closed loop of ``scenario`` for the design ``result`` (see :class:`ClosedLoop`).

    ``sample`` makes the true plant, the uncertainty and measurement noise inputs (campaigns). The
    plant is ``sample.system``, else the scenario's (``Scenario(plant=System)``), else the design model.

    Raises
    ------
    DesignError
        The scenario does not fit the design (sizes, missing ``delta``, ``eta``
        or ``x0``, a run-time reference, a true plant of other sizes or names).
    """
    system, c = result.system, result.controller
    n, npar = system.n, c.n_params
    where = f"scenario {scenario.name}"
    if result.reference.generator is None:
        raise DesignError(f"{where}: the design's reference is given at run time; simulation needs Reference.symbolic")
    x = system.x
    tau, t0 = ca.SX.sym("tau"), ca.SX.sym("t0")
    dh = ca.SX.sym("delta_hat", npar)
    tu = t0 + tau if scenario.time == "global" else tau
    tsym = ca.SX.sym("t")
    theta = sample.theta if sample is not None else ca.SX(0, 1)
    v = ca.SX.sym("v", n) if sample is not None and sample.noise else ca.SX(0, 1)
    ext = ca.vertcat(dh, theta, v)  # what every function takes as "delta_hat"
    xm = x + v if v.numel() else x  # the state the controller and the cost see
    if sample is not None and sample.delta is not None:
        dt_expr = _only(_as_sx(sample.delta(tsym), npar, f"{where}: the campaign's delta(t)"), (tsym, theta),
                        f"{where}: the campaign's delta(t)", "the time t and the campaign's parameters")
    elif npar and scenario.delta is None:
        raise DesignError(f"{where}: delta (the true parameters, {npar} entries like delta_hat) is required")
    elif scenario.delta is None:
        dt_expr = ca.SX.zeros(npar, 1)
    elif callable(scenario.delta):
        dt_expr = _call(scenario.delta, (tsym,), npar, f"{where}: delta(t)",
                        "the time t (an uncertainty that depends on the state is delta_b(x, t))")
    else:
        dt_expr = _as_sx(scenario.delta, npar, f"{where}: delta")
    extra = ext.numel() > npar  # campaign inputs: the functions of the true plant and Delta take them too
    delta_true = _fn("delta_true", [tsym] + ([ext] if extra else []), [dt_expr],
                     ["t"] + (["delta_hat"] if extra else []), ["delta"])
    dtrue = delta_true(tu, ext) if extra else delta_true(tu)
    yd = result.reference.generator(tau)
    u = c.controller(xm, yd, dh)
    sampled_plant = sample is not None and sample.system is not None
    explicit = scenario.delta_b is not None or scenario.delta_f is not None
    physical = c.case == "parameters"  # the uncertainty is the model's own parameters (PhysicalParameters)
    if physical and scenario.add_delta:
        raise DesignError(f"{where}: add_delta: with PhysicalParameters there is no modelled Delta b to add on top of "
                          "the plant (its difference from the design model is the uncertainty; give delta_b for a "
                          "further term)")
    # the true plant (or, PhysicalParameters, the model at the true parameters) is the uncertainty: no modelled term
    plant_is_all = scenario.plant is not None and not scenario.add_delta
    added_nothing = not (sampled_plant or explicit) and (plant_is_all or physical)
    if not added_nothing:
        db, injection = _true_delta_b(result, scenario, x, tu, dtrue)
    else:
        db = ca.SX.zeros(system.m, 1)
        injection = ("none added: the true plant is the uncertainty" if plant_is_all else
                     "the design model at the true parameters delta (PhysicalParameters)")
    f_true, g_true = system.f, system.g
    plant_sys = sample.system if sampled_plant else true_plant(result, scenario)
    if plant_sys is not None:
        f_true = ca.substitute(plant_sys.f, plant_sys.x, x)
        g_true = ca.substitute(plant_sys.g, plant_sys.x, x)
    elif physical:
        f_true, g_true = system.parameters.plant(dtrue)  # the model at the true parameters
    if scenario.delta_f is not None:
        df = _call(scenario.delta_f, (x, tu), n, f"{where}: delta_f(x, t)", "the state x and the time t")
        injection = "Delta f(x, t) of the scenario (state coordinates)"
    else:
        A = result.linearization.A(x) if f_true is system.f else _normal_form(result, f_true, g_true, x)[1]
        sol = ca.solve(A, db) if A.size1() == A.size2() else ca.mtimes(A.T, ca.solve(ca.mtimes(A, A.T), db))
        df = ca.mtimes(g_true, sol)
        if not added_nothing:
            injection += "; matched: Delta f = g(x) A(x)^+ Delta b"
    us = ca.SX.sym("u", system.p)
    plant = _fn("plant", [x, us, tau, t0] + ([ext] if extra else []), [f_true + ca.mtimes(g_true, us) + df],
                ["x", "u", "tau", "t0"] + (["delta_hat"] if extra else []), ["xdot"])
    uncertainty = _fn("delta_f", [x, tau, t0] + ([ext] if extra else []), [df],
                      ["x", "tau", "t0"] + (["delta_hat"] if extra else []), ["delta_f"])
    xdot = f_true + ca.mtimes(g_true, u) + df
    args, names = [x, tau, ext, t0], ["x", "tau", "delta_hat", "t0"]
    rhs = _fn("closed_loop", args, [xdot], names, ["xdot"])
    jac = _fn("closed_loop_jac", args, [ca.jacobian(xdot, x)], names, ["J"])
    z = c.error(x, yd)
    V = c.lyapunov(x, yd)
    vdot_chain = ca.jtimes(V, x, xdot) + ca.jacobian(V, tau)
    P, Bt = ca.DM(result.certificate.P), ca.DM(result.certificate.Bt)
    w = ca.mtimes(Bt.T, ca.mtimes(P, z))
    bound_true, unmodelled = dtrue, ca.SX.zeros(1, 1)
    if plant_sys is not None or physical:
        # The true plant is the uncertainty: the Delta b the outputs really see, from the two plants, and the part
        # of it the declared structure models (the ISS bound's e_Delta) with the rest as a further input.
        db = _actual_delta_b(result, f_true + df, g_true, x, u)
        if physical:  # the structure is the model at theta = delta: the rest is what that model does not explain
            bound_true = dtrue
            if plant_sys is None and df.is_zero():  # the plant is that model: nothing left, by construction
                rest = ca.SX.zeros(system.m, 1)
            else:
                rest = db - _actual_delta_b(result, *system.parameters.plant(dtrue), x, u)
        else:
            bound_true, rest = _structured_part(result, scenario, db, tu)
        unmodelled = ca.norm_2(rest)
    iss_bound = c.iss_bound(x, yd, dh, bound_true) + 2 * ca.norm_2(w) * unmodelled
    idx, off = [], 0
    for r in result.linearization.relative_degree:
        idx.append(off)
        off += r
    probe = _fn("probe", args,
                [z, u, w, V, c.vdot(x, yd, dh, db), vdot_chain, iss_bound, dtrue, db,
                 result.cost_integrand(xm, yd), z[idx], unmodelled],
                names, ["z", "u", "w", "V", "vdot", "vdot_chain", "bound", "delta", "delta_b", "F", "e",
                        "unmodelled"])
    tl, tau0 = ca.SX.sym("t"), ca.SX.sym("tau0")
    p = ca.vertcat(ext, t0, tau0)

    def sub(e):  # the integrator's time is tau - tau0
        return ca.substitute(e, tau, tau0 + tl)

    # J and int |u|^2 ride along as two extra states (one evaluation of u per step, not two)
    acc = ca.SX.sym("acc", 2)
    quad = ca.vertcat(result.cost_integrand(xm, yd), ca.sumsqr(u))
    dae = {"x": ca.vertcat(x, acc), "p": p, "t": tl, "ode": sub(ca.vertcat(xdot, quad))}
    x0, src = _initial_state(result, scenario)
    exact_sign = type(c.switching).__name__ == "Sign" and c.switches
    switched = None
    if exact_sign and c.switched is not None:
        uc, U, s = c.switched(xm, yd, dh)
        switched = _fn("switched_loop", args,
                       [f_true + ca.mtimes(g_true, uc) + df, ca.mtimes(g_true, U), s,
                        result.cost_integrand(xm, yd), uc, U],
                       names, ["F", "G", "s", "F_cost", "u_c", "U"])
    return ClosedLoop(dae=dae, rhs=rhs, plant=plant, jac=jac, probe=probe, delta_true=delta_true,
                      x0=tuple(float(v) for v in x0), x0_source=src, t_f=float(result.cost.t_f), n_params=npar,
                      exact_sign=exact_sign, injection=injection, switched=switched, n_extra=ext.numel() - npar,
                      uncertainty=uncertainty,
                      input_matrix=_fn("g", [x] + ([ext] if extra else []), [g_true],
                                       ["x"] + (["delta_hat"] if extra else []), ["g"]),
                      true_plant=plant_sys)


def spectral_radius(result, cl: ClosedLoop, delta_hat) -> float:
    """Largest spectral radius of the closed-loop Jacobian at ``x0`` and sampled states of the domain.

    Rounded to 6 significant digits: it chooses integrator steps, which must be the same on every machine.

    Where the closed loop is not differentiable the Jacobian is not finite:
    ``|L|`` (Frobenius norm, ``sqrt(sum L_ij^2)``) of eq. ``case2`` at a state
    where ``L`` vanishes gives ``0 / 0``. There the Jacobian is taken at a state
    next to it (``1e-6`` of the domain's width away, towards its inside), a
    one-sided limit of the Jacobians around it; a sample still without one is
    left out (logged).

    Raises
    ------
    SimulationError
        No sampled state has a finite Jacobian.
    """
    lo, up = (np.asarray(b, dtype=float) for b in result.system.domain)
    pts = sample_domain(lo, up, LinearizationOptions(random_points=256, grid_points=81, max_corners=16, seed=7))
    X = np.hstack([np.array(cl.x0)[:, None], pts])
    n, N = X.shape
    taus = np.linspace(0.0, cl.t_f, 5)[np.arange(N) % 5]
    dh = np.asarray(delta_hat, float).ravel()[:, None]
    jac = cl.jac.map(N)

    def blocks(X):
        Js = np.array(jac(X, taus[None, :], np.tile(dh, (1, N)), np.zeros((1, N))))
        return [Js[:, j * n:(j + 1) * n] for j in range(N)]

    Js = blocks(X)
    bad = [j for j in range(N) if not np.all(np.isfinite(Js[j]))]
    found = len(bad)
    rng = np.random.default_rng(11)
    towards = np.where(X <= 0.5 * (lo + up)[:, None], 1.0, -1.0)  # into the domain
    for _ in range(3 if bad else 0):
        near = blocks(X + 1e-6 * (up - lo)[:, None] * rng.uniform(0.5, 1.0, (n, 1)) * towards)
        for j in [j for j in bad if np.all(np.isfinite(near[j]))]:
            Js[j] = near[j]
            bad.remove(j)
        if not bad:
            break
    if found:
        _log.info("spectral radius: the closed-loop Jacobian is not finite at %d of %d sampled states (not "
                  "differentiable there, e.g. |L| where L = 0): %d taken next to them, %d left out",
                  found, N, found - len(bad), len(bad))
    good = [J for j, J in enumerate(Js) if j not in bad]
    if not good:
        raise SimulationError("the closed-loop Jacobian is not finite at any sampled state of the domain, so the "
                              "RK4 step cannot be chosen; give IntegratorSpec(step=...)")
    # rounded to 6 significant digits: it sets integrator steps, which must not carry LAPACK's last bits
    return round_sig(max(float(np.max(np.abs(np.linalg.eigvals(J)))) for J in good))

#: The variants designed so far, per design and the variant's spec.
_VARIANTS = OwnedCache(32)


def scenario_design(result, scenario: Scenario):
    """The design a scenario runs: ``result``, or its ``variant`` (another ``es.design`` of the same system).

    A variant is designed once per ``result`` (its verification, analysis, tuning and probes share it) and
    reuses the linearization of ``result``.
    """
    if not scenario.variant:
        return result
    try:
        spec = dataclasses.replace(result.spec, scenarios=(), **scenario.variant)
    except TypeError as exc:
        raise DesignError(f"scenario {scenario.name}: variant names a field Design does not have ({exc})") from None

    def make():
        try:
            return run_design(result.system, spec, reuse=result)
        except EsiacError as exc:
            raise type(exc)(f"scenario {scenario.name}: variant: {exc}") from None

    return _VARIANTS.get(result, repr(spec), make)
