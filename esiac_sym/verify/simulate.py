"""Verification stage: closed-loop simulation of a scenario over N learning iterations.

The plant is eq. ``model`` with the scenario's true uncertainty, the
controller is ``u = u_n + u_r`` of the design (eq. ``full``), and between
cycles the MES updates ``delta_hat`` (eq. ``esa`` or the discrete eq.
``esa_gen``) from the cost ``J`` of the cycle (eq. ``cost``), accumulated as a
quadrature state. Every cycle starts from the scenario's ``x0`` and runs the
tracking task over ``tau in [0, t_f]``.

One cycle function (a ``casadi.integrator``, or the set-valued step of
:mod:`esiac_sym.verify.stiff`) is built per scenario and reused for every
cycle: the cycle's ``delta_hat``, its start time ``k t_f`` and a time offset
are parameters. Fixed-step loops are code-generated and compiled once
(:mod:`esiac_sym.codegen.compile_cache`, a cache keyed by the generated source). The
methods (:class:`~esiac_sym.verify.scenario.IntegratorSpec`):

* the exact ``sign`` of eq. ``case2`` has no derivative a Newton iteration
  could use and, once the loop slides, makes an adaptive step collapse:
  CVODES stops with "too much work" (bounded by ``max_num_steps`` per sample
  interval) and the implicit collocation's Newton fails; an explicit fixed
  step chatters around the sliding surface below the stability limit
  ``2.785 / rho`` of the stiff loop (the robust term ``Bt' P z |L|^2`` of eq.
  ``case2`` with ``L = G`` is a gain of about ``|G|^2 = 2.2e4`` for the
  manipulator, so ``h ~ 1e-4``). ``"auto"`` integrates such loops with
  ``"implicit_sign"``: the set-valued implicit step of the sign, which slides
  on the surface and converges to the Filippov solution, extrapolated to order
  4 so that one macro-step spans a sample interval; ``"rk4"`` on request;
* smooth loops (Case 1, a boundary layer) go to CVODES (BDF, stiff).

Continuous MES (eqs. ``mes``, ``esa_gen``) are read as sampled data: the
estimate of cycle k is their output at ``k t_f``, and their state is integrated
over the cycle with ``J`` of the previous cycle held.

A fault (integrator failure, divergence, a NaN or Inf in the state or in the cost, wall time) ends the
scenario: :class:`SimulationResult` keeps the completed iterations and a
:class:`Fault` with the iteration, the time and a hint.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass, field
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from ..codegen import compile_cache
from ..codegen.build import host_compiler
from ..errors import DesignError, SimulationError
from . import stiff
from .closed_loop import ClosedLoop, build_closed_loop, spectral_radius
from .scenario import Scenario

__all__ = ["ClosedLoop", "IntegratorInfo", "Fault", "SimulationResult", "Simulator", "build_closed_loop",
           "simulate", "RK4_STABILITY", "STEP_FRACTION", "InPlaceFunction", "DIVERGENCE"]

_log = logging.getLogger(__name__)

#: Extent of the RK4 stability region on the negative real axis.
RK4_STABILITY = 2.785
#: Default fixed RK4 step as a fraction of its stability limit ``2.785 / rho``: the stiff |G|^2 mode of
#: eq. case2 is then integrated to about 4e-6 relative in J (0.9 of the limit gives 2e-4).
STEP_FRACTION = 0.5
#: A state beyond this (absolute) is a divergence.
DIVERGENCE = 1e6


@dataclass(frozen=True)
class IntegratorInfo:
    """The integrator used and why."""

    method: str
    plugin: str
    options: Tuple[Tuple[str, object], ...]
    step: Optional[float]
    reason: str
    rho: Optional[float]
    jit: bool

    def to_dict(self) -> dict:
        return {"method": self.method, "plugin": self.plugin, "options": dict(self.options), "step": self.step,
                "reason": self.reason, "spectral_radius": self.rho, "jit": self.jit,
                "rk4_stability_limit": None if not self.rho else RK4_STABILITY / self.rho}


@dataclass(frozen=True)
class Fault:
    """Why a scenario stopped early."""

    iteration: int
    time: Optional[float]
    kind: str
    message: str
    hint: str

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def __str__(self) -> str:
        at = f" at tau = {self.time:.6g} s" if self.time is not None else ""
        return f"iteration {self.iteration}{at}: {self.kind}: {self.message} ({self.hint})"


@dataclass(frozen=True)
class SimulationResult:
    """Trajectories of the completed iterations (N of them).

    ``X`` is N x n x S (S samples ``tau`` per cycle), ``J`` and ``effort``
    (``int |u|^2``) are N, ``delta_hat`` N x n_params (the estimate each cycle
    ran with), ``mes_state`` (N + 1) x s, ``delta_hat_next`` the estimate for a
    next cycle. ``timing`` (seconds) varies run to run; nothing else does.

    Returned by :func:`simulate`.

    Parameters
    ----------
    scenario : Scenario
        The scenario run.
    closed_loop : ClosedLoop
        The closed loop integrated (:class:`~esiac_sym.verify.closed_loop.ClosedLoop`:
        its functions, ``x0``, ``t_f``).
    integrator : IntegratorInfo
        The integration method used and why.
    tau : numpy.ndarray
        The S sample times of a cycle, ``0 .. t_f``.
    X : numpy.ndarray
        N x n x S, the state at the samples of each completed cycle.
    J : numpy.ndarray
        N, the cost of each cycle (eq. ``cost``).
    effort : numpy.ndarray
        N, ``int |u|^2`` of each cycle.
    delta_hat : numpy.ndarray
        N x n_params, the estimate each cycle ran with.
    mes_state : numpy.ndarray
        (N + 1) x s, the estimator's state before each cycle and after the last.
    delta_hat_next : numpy.ndarray
        The estimate for a next cycle.
    fault : Fault or None
        Why the run stopped early (iteration, time, kind, message, hint); None
        when every iteration completed.
    timing : tuple of (str, float)
        ``("build_s", ...)`` and ``("run_s", ...)`` in seconds.
    """

    scenario: Scenario = field(repr=False)
    closed_loop: ClosedLoop = field(repr=False)
    integrator: IntegratorInfo
    tau: np.ndarray = field(repr=False)
    X: np.ndarray = field(repr=False)
    J: np.ndarray
    effort: np.ndarray = field(repr=False)
    delta_hat: np.ndarray = field(repr=False)
    mes_state: np.ndarray = field(repr=False)
    delta_hat_next: np.ndarray = field(repr=False)
    fault: Optional[Fault]
    timing: Tuple[Tuple[str, float], ...] = ()

    @property
    def iterations(self) -> int:
        return int(self.J.size)

    @property
    def t0(self) -> np.ndarray:
        """Global start time of each completed cycle."""
        return np.arange(self.iterations) * self.closed_loop.t_f


class InPlaceFunction:
    """A CasADi function evaluated in place on NumPy arrays ``ins`` and ``outs`` (no DM conversions per call).

    Calling it fills ``outs`` with NaN (a failed evaluation never leaves old results), evaluates, and
    returns the function's status.
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.buf, self.eval = fn.buffer()
        self.ins = [np.zeros(fn.numel_in(i)) for i in range(fn.n_in())]
        self.outs = [np.zeros(fn.numel_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outs):
            self.buf.set_res(i, memoryview(a))

    def __call__(self) -> int:
        for a in self.outs:
            a.fill(np.nan)
        self.eval()
        return self.buf.ret()



class Simulator:
    """Builds the closed loop and its integrator once; :meth:`run` does the learning iterations.

    Parameters
    ----------
    result : DesignResult
    scenario : Scenario
    samples, method, step : optional
        Overrides of the scenario's :class:`IntegratorSpec` (used for accuracy probes).
    """

    def __init__(self, result, scenario: Scenario, *, jit: Optional[bool] = None, step: Optional[float] = None,
                 rtol: Optional[float] = None, atol: Optional[float] = None, sample=None, extra=None):
        t_start = time.perf_counter()
        self.result, self.scenario = result, scenario
        self.cl = build_closed_loop(result, scenario, sample)
        #: the campaign's inputs appended to delta_hat (closed_loop.SampleInputs); set per sample by set_sample
        self.extra = np.zeros(self.cl.n_extra) if extra is None else np.asarray(extra, dtype=float).ravel()
        spec = scenario.integrator
        self.tau = np.linspace(0.0, self.cl.t_f, spec.samples)
        self._rtol = spec.rtol if rtol is None else rtol
        self._atol = spec.atol if atol is None else atol
        self._x0aug = np.concatenate([self.cl.x0, [0.0, 0.0]])
        self.info, self._I = self._build(spec, jit, step)
        self._mes_int = None
        self._mes_buf = None
        self._localizer = None
        self._eval = None
        self.build_time = time.perf_counter() - t_start
        _log.info("scenario %s: %s (%s), built in %.3f s", scenario.name, self.info.method, self.info.reason,
                  self.build_time)

    def set_sample(self, extra, x0) -> None:
        """A campaign's sample: the closed loop's extra inputs (true plant, Delta) and the initial state."""
        self.extra = np.asarray(extra, dtype=float).ravel()
        self._x0aug = np.concatenate([np.asarray(x0, dtype=float).ravel(), [0.0, 0.0]])
        if self._eval is not None:
            self._arg_x0[:] = self._x0aug

    def _ext(self, delta_hat) -> np.ndarray:
        return np.concatenate([np.asarray(delta_hat, dtype=float).ravel(), self.extra])

    # -- integrator -------------------------------------------------------------------------------------------
    def _build(self, spec, jit, step):
        cl, dt = self.cl, self.tau[1] - self.tau[0]
        method = spec.method
        rho = None
        if method == "auto":
            if cl.exact_sign and cl.switched is not None:
                method, reason = stiff.METHOD, (
                    f"exact sign of the robust term ({self.result.controller.equation}): the set-valued implicit step "
                    "(no chattering, converges to the Filippov solution), the stiff high-gain term linearly implicit, "
                    f"extrapolated to order {stiff.ORDER} where the loop is smooth")
            elif cl.exact_sign:
                method, reason = "rk4", (f"exact sign of the robust term ({self.result.controller.equation}): adaptive "
                                         "steps collapse in sliding mode, so fixed-step RK4 below the loop's "
                                         "stability limit")
            else:
                method, reason = "cvodes", "smooth closed loop: adaptive BDF (CVODES), stiff-capable"
        else:
            reason = "chosen in the scenario"
        if method == stiff.METHOD and cl.switched is None:
            raise DesignError(f"scenario {self.scenario.name}: integrator method {stiff.METHOD!r} needs a robust law "
                              f"that switches with the exact sign (eq. case2 or case3 with Sign()); "
                              f"{self.result.controller.equation} does not")
        h = step if step is not None else spec.step
        if method in ("rk4", "rosenbrock", "collocation", stiff.METHOD) or h is not None:
            rho = spectral_radius(self.result, cl, self._ext(self.initial_delta_hat()))
        if method == "rk4" and h is None:
            h = dt if rho == 0 else min(dt, STEP_FRACTION * RK4_STABILITY / rho)
            reason += f"; step {STEP_FRACTION:g} * 2.785 / rho = {h:.3g} s (rho = {rho:.4g} 1/s)" if h < dt else \
                f"; step = sample interval {h:.3g} s"
        elif method == "collocation" and h is None:
            h = dt
        elif method == stiff.METHOD:
            h = dt if h is None else min(float(h), dt)
            reason += f"; macro-step {h:.3g} s, graded from {stiff.H0_FRACTION:g} / rho = " + \
                f"{stiff.H0_FRACTION / rho:.3g} s at the cycle's start (rho = {rho:.4g} 1/s)" if rho else ""
        if jit is None:
            jit = spec.jit if spec.jit is not None else method in ("rk4", "rk45", stiff.METHOD)
        if not isinstance(self._dae(), dict):
            jit = False  # already compiled
        cc = host_compiler() if jit else None
        jit = bool(jit and cc)
        opts, plugin = self._options(method, h, dt, rho)
        if method == stiff.METHOD:
            I, nsteps = stiff.cycle_function(cl.switched, len(cl.x0), self.result.system.m, cl.n_params + cl.n_extra,
                                             self.tau, h, opts["h0"])
            opts["steps_per_cycle"] = nsteps
        else:
            I = ca.integrator("cycle", plugin, self._dae(), 0.0, self.tau, opts)
        self.library, self.cache_hit = None, False
        if jit:  # compiled once per generated source (esiac_sym.codegen.compile_cache), then loaded from the cache
            try:
                fn, hit, where = compile_cache.compile_function(I, cc)
            except RuntimeError as exc:  # e.g. a plugin CasADi cannot code-generate
                fn, hit, where = None, False, " ".join(str(exc).split())[-200:]
            if fn is None:
                _log.warning("compiling the closed loop failed (%s); using the CasADi virtual machine", where)
                jit = False
            else:
                I, self.library, self.cache_hit = fn, where, hit
        info = IntegratorInfo(method=method, plugin=plugin, options=tuple(sorted(opts.items())),
                              step=None if h is None else float(h), reason=reason, rho=rho, jit=jit)
        return info, I

    def _dae(self):
        """The DAE the integrator integrates (the symbolic closed loop; :mod:`esiac_sym.verify.targets.sil` swaps
        it)."""
        return self.cl.dae

    def _options(self, method, h, dt, rho=None):
        spec = self.scenario.integrator
        if method == stiff.METHOD:
            h0 = stiff.H0_FRACTION / rho if rho else None
            return {"step": float(h), "order": stiff.ORDER, "h0": h0, "growth": stiff.GROWTH}, "esiac_sym"
        adaptive = {"reltol": self._rtol, "abstol": self._atol, "max_num_steps": spec.max_num_steps}
        if method == "cvodes":
            return dict(adaptive, disable_internal_warnings=True), "cvodes"
        if method == "rk45":
            return dict(adaptive), "erk"
        if method == "rosenbrock":
            return (dict(step_size=float(h)) if h is not None else dict(adaptive)), "rosenbrock"
        if method == "collocation":
            nfe = int(np.ceil(self.cl.t_f / h - 1e-9))
            return {"number_of_finite_elements": nfe, "interpolation_order": 3, "collocation_scheme": "radau"}, \
                "collocation"
        if ca.has_integrator("erk"):
            return {"method": "rk4", "step_size": float(h)}, "erk"
        return {"number_of_finite_elements": int(np.ceil(dt / h - 1e-9))}, "rk"  # pragma: no cover - casadi < 3.8

    # -- one cycle --------------------------------------------------------------------------------------------
    def cycle(self, k: int, delta_hat) -> Tuple[np.ndarray, float, float]:
        """Integrate cycle ``k`` with ``delta_hat``: ``(X (n x S), J, int |u|^2)``.

        Raises
        ------
        SimulationError
            The integrator failed, or the state or ``J`` is not finite or diverges.
        """
        if self._eval is None:  # evaluate in place: no DM conversions (a third of a cycle's time otherwise)
            self._buf, self._eval = self._I.buffer()
            self._arg_x0, self._arg_p = self._x0aug.copy(), np.zeros(self.cl.n_params + self.cl.n_extra + 2)
            self._res_xf = np.zeros(self._x0aug.size * self.tau.size)
            self._buf.set_arg(0, memoryview(self._arg_x0))
            self._buf.set_arg(2, memoryview(self._arg_p))
            self._buf.set_res(0, memoryview(self._res_xf))
        npe = self.cl.n_params + self.cl.n_extra
        self._arg_p[:npe] = self._ext(delta_hat)
        self._arg_p[npe] = k * self.cl.t_f
        self._res_xf.fill(np.nan)  # a failed evaluation may leave the buffer as it was: never read old results
        try:
            self._eval()
        except RuntimeError as exc:
            raise SimulationError(_short(exc)) from None
        status = self._buf.ret()
        if status != 0:  # e.g. CasADi's NaN/Inf check of the fixed-step integrators returns 1 without raising
            raise SimulationError(f"integrator stopped (status {status}): NaN or Inf detected in the closed loop")
        n = self._x0aug.size - 2
        Xa = self._res_xf.reshape(self.tau.size, n + 2).T
        X, q = Xa[:n].copy(), Xa[n:, -1].copy()
        if not np.all(np.isfinite(X)):
            raise SimulationError("non-finite state")
        if not np.all(np.isfinite(q)):
            raise SimulationError(f"non-finite cost J = {q[0]:g} (the state stays finite)" if not np.isfinite(q[0])
                                  else "non-finite control effort int |u|^2 (the state stays finite)")
        if np.max(np.abs(X)) > DIVERGENCE:
            raise SimulationError(f"diverged: |x| reached {np.max(np.abs(X)):.3g}")
        return X, float(q[0]), float(q[1])

    def _locate(self, k: int, delta_hat) -> Tuple[Optional[float], str, str]:
        """Walk the failing cycle one sample interval at a time: ``(tau, detail, what)``.

        ``tau`` is the start of the sample interval where it fails; ``what`` is ``"state"`` or ``"cost"``
        (a NaN or Inf there), ``"divergence"`` (``|x|`` past ``DIVERGENCE``), ``"integrator"`` (the
        integrator stopped on finite values) or ``""`` (not reproduced within 30 s).
        """
        if self._localizer is None:
            if self.info.method == stiff.METHOD:
                self._localizer, _ = stiff.cycle_function(
                    self.cl.switched, len(self.cl.x0), self.result.system.m, self.cl.n_params + self.cl.n_extra,
                    self.tau[:2],
                    self.info.step, dict(self.info.options)["h0"], final_only=True)
            else:
                opts, plugin = self._options(self.info.method, self.info.step, self.tau[1] - self.tau[0])
                self._localizer = ca.integrator("probe", plugin, self._dae(), 0.0, self.tau[1] - self.tau[0], opts)
        n = self._x0aug.size - 2
        x = self._x0aug.copy()
        deadline = time.perf_counter() + 30.0
        for j in range(self.tau.size - 1):
            p = np.concatenate([self._ext(delta_hat), [k * self.cl.t_f, self.tau[j]]])
            good = f"last good state x = {np.array2string(x[:n], precision=4)}, J so far {x[n]:.4g}"
            try:
                x = np.array(self._localizer(x0=x, p=p)["xf"]).ravel()
            except RuntimeError:
                return float(self.tau[j]), good, self._nonfinite_rhs(x, p)
            if not np.all(np.isfinite(x[:n])):
                return float(self.tau[j]), good, "state"
            if not np.all(np.isfinite(x[n:])):
                return float(self.tau[j]), good, "cost"
            if np.max(np.abs(x[:n])) > DIVERGENCE:
                return float(self.tau[j]), f"|x| grows past {DIVERGENCE:g}", "divergence"
            if time.perf_counter() > deadline:
                return None, "", ""
        return None, "", ""

    def _nonfinite_rhs(self, x, p) -> str:
        """Re-step the failing sample interval by hand (RK4): does the state or the cost become NaN/Inf first?"""
        dae = self._dae()
        if not isinstance(dae, dict):
            return "integrator"
        f = ca.Function("rhs", [dae["x"], dae["p"], dae["t"]], [dae["ode"]])
        n = self._x0aug.size - 2
        dt = float(self.tau[1] - self.tau[0])
        steps = int(np.ceil(dt / self.info.step - 1e-9)) if self.info.step else 50
        h = dt / steps

        def which(v):
            return "" if np.all(np.isfinite(v)) else ("state" if not np.all(np.isfinite(v[:n])) else "cost")

        t = 0.0
        with np.errstate(all="ignore"):
            for _ in range(steps):
                k1 = np.array(f(x, p, t)).ravel()
                k2 = np.array(f(x + h / 2 * k1, p, t + h / 2)).ravel()
                k3 = np.array(f(x + h / 2 * k2, p, t + h / 2)).ravel()
                k4 = np.array(f(x + h * k3, p, t + h)).ravel()
                for v in (k1, k2, k3, k4):
                    if which(v):
                        return which(v)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                if which(x):
                    return which(x)
                t += h
        return "integrator"

    def _hint(self, msg: str, kind: str = "") -> str:
        growing = "the closed loop diverges: check x0, the true uncertainty against the design's bound (eq. upb) " \
                  "and the gains"
        if kind == "non-finite cost":
            return ("the cost integrand F(z) overflowed while the state stayed finite: check the cost (a CustomCost "
                    "that grows too fast, e.g. exp of |z|^2) and the weights against the tracking errors of x0")
        if kind == "non-finite state":
            return ("the closed loop evaluated to NaN or Inf (a division by zero, sqrt or log of a negative "
                    "number, an overflow): check the model and the scenario's delta, delta_f, delta_b along the "
                    "trajectory from the last good state, or " + growing)
        if "TOO_MUCH_WORK" in msg or "rootfinder" in msg or "CONV_FAIL" in msg or "ERR_FAIL" in msg:
            if self.cl.exact_sign:
                return (f"the exact sign of {self.result.controller.equation} chatters (sliding mode) and the "
                        "adaptive/implicit step "
                        "collapses: use IntegratorSpec(method='rk4') (fixed step) or switching=es.BoundaryLayer(eps)")
            return "the loop is stiff or not smooth (use method='rk4' with a small step), or " + growing
        info = self.info
        if info.method in ("rk4", "rosenbrock", "collocation") and info.rho and info.step \
                and info.method == "rk4" and info.step > RK4_STABILITY / info.rho:
            return (f"fixed step {info.step:.3g} s exceeds the RK4 stability limit {RK4_STABILITY / info.rho:.3g} s: "
                    "reduce the step, or use method='cvodes' (BDF)")
        return growing + " (the step is within the integrator's stability limit)" if info.step else growing

    def _estimator_diverged(self, k: int, dh, previous) -> str:
        """The hint when it is the estimator that diverged, not the loop: the estimate the failing cycle ran with
        is over ``ESTIMATE_BLOWUP`` times (1 + the largest of its start and the true ``|Delta|``); else ''."""
        mes = self.result.mes
        if mes is None or k == 0:
            return ""
        start = float(np.linalg.norm(self.initial_delta_hat()))
        true = self.scenario.delta
        scale = 1.0 + max(start, float(np.linalg.norm(true)) if true is not None and not callable(true) else 0.0)
        size = float(np.linalg.norm(dh))
        if np.isfinite(size) and size <= ESTIMATE_BLOWUP * scale:
            return ""
        path = ", ".join(f"{float(np.linalg.norm(d)):.3g}" for d in list(previous)[-3:])
        return (f"the estimator diverged, not the loop: the MES {mes.variant} ({mes.equation}) moved delta_hat to "
                f"|delta_hat| = {size:.3g} (|delta_hat| of the iterations before: {path}; start {start:.3g}), over "
                f"{ESTIMATE_BLOWUP:g} x (1 + its start or |Delta|), and the cycle run with it failed: reduce its "
                "step (gamma), bound it (bounds=(lo, hi)), or for the Newton ES use NewtonMES(regularization=..., "
                "max_step=[...]) (a regularized step in a trust box)")

    # -- learning iterations ----------------------------------------------------------------------------------
    def initial_delta_hat(self):
        mes = self.result.mes
        if mes is None:
            return np.zeros(self.cl.n_params)
        return np.asarray(mes.initial_delta_hat, dtype=float)

    def _mes_continuous(self, k, state, J):
        mes = self.result.mes
        if self._mes_int is None:
            s, t, Jp, t0 = ca.SX.sym("s", len(mes.initial_state)), ca.SX.sym("t"), ca.SX.sym("J"), ca.SX.sym("t0")
            dae = {"x": s, "p": ca.vertcat(Jp, t0), "t": t, "ode": mes.rhs(t0 + t, s, Jp)}
            self._mes_int = ca.integrator("mes", "cvodes", dae, 0.0, self.cl.t_f,
                                          {"reltol": 1e-11, "abstol": 1e-13, "max_num_steps": 100000})
        nxt = np.array(self._mes_int(x0=state, p=[J, k * self.cl.t_f])["xf"]).ravel()
        return nxt, np.array(mes.output((k + 1) * self.cl.t_f, nxt)).ravel()

    def mes_next(self, k, J, state, dh):
        """MES update after cycle k: ``(state, delta_hat for cycle k + 1)``."""
        mes = self.result.mes
        if mes is None:
            return state, dh
        if mes.kind == "discrete":
            if self._mes_buf is None:  # evaluated in place, as the cycle (no DM conversions)
                self._mes_buf = InPlaceFunction(mes.step)
            f = self._mes_buf
            f.ins[0][:] = k
            f.ins[1][:] = J
            f.ins[2][:] = np.asarray(state, dtype=float).ravel()
            f()
            return f.outs[0].copy(), f.outs[1].copy()
        return self._mes_continuous(k, state, J)

    def run(self, iterations: Optional[int] = None, progress: Optional[bool] = None) -> SimulationResult:
        """Run the learning iterations (default: the scenario's) and return the trajectories.

        A fault ends the run early; it is returned in ``SimulationResult.fault``, not raised.
        ``progress``: a tqdm bar over the iterations (default: only when stderr is a TTY).
        """
        N = self.scenario.iterations if iterations is None else int(iterations)
        mes = self.result.mes
        dh = self.initial_delta_hat()
        state = np.asarray(mes.initial_state, dtype=float) if mes is not None else np.zeros(0)
        if mes is not None and mes.kind == "continuous":
            dh = np.array(mes.output(0.0, state)).ravel()
        Xs, Js, Es, Ds, Ss = [], [], [], [], [state]
        fault = None
        t_start = time.perf_counter()
        show = sys.stderr.isatty() if progress is None else progress
        it = range(N)
        bar = None
        if show:
            from tqdm import tqdm

            bar = tqdm(it, desc=self.scenario.name, unit="it", leave=False)
            it = bar
        try:
            for k in it:
                if time.perf_counter() - t_start > self.scenario.integrator.max_wall_time:
                    fault = Fault(k, None, "wall time", f"exceeded {self.scenario.integrator.max_wall_time:g} s",
                                  "raise IntegratorSpec.max_wall_time or use a faster method")
                    break
                try:
                    X, J, E = self.cycle(k, dh)
                except SimulationError as exc:
                    msg = str(exc)
                    tf, extra, what = self._locate(k, dh)
                    kind = _fault_kind(msg, what)
                    fault = Fault(k, tf, kind, msg + (f"; {extra}" if extra else ""),
                                  self._estimator_diverged(k, dh, Ds) or self._hint(msg, kind))
                    _log.warning("scenario %s: %s", self.scenario.name, fault)
                    break
                try:
                    state_next, nxt = self.mes_next(k, J, state, dh)
                    if not (np.all(np.isfinite(state_next)) and np.all(np.isfinite(nxt))):
                        raise SimulationError("non-finite estimator state or estimate")
                except (RuntimeError, SimulationError) as exc:  # e.g. the continuous MES's CVODES
                    fault = Fault(k, float(self.cl.t_f), "estimator failure",
                                  f"{_short(exc)} (MES update after the cycle, J = {J:.6g})",
                                  "the MES update on this J failed: check the MES tuning (a, kappa, omega) against "
                                  "the scale of J (the cost weights)")
                    _log.warning("scenario %s: %s", self.scenario.name, fault)
                    break
                Xs.append(X)
                Js.append(J)
                Es.append(E)
                Ds.append(dh)
                state = state_next
                Ss.append(state)
                dh = nxt
        finally:
            if bar is not None:
                bar.close()
        run_time = time.perf_counter() - t_start
        n = len(self.cl.x0)
        return SimulationResult(
            scenario=self.scenario, closed_loop=self.cl, integrator=self.info, tau=self.tau,
            X=np.array(Xs) if Xs else np.zeros((0, n, self.tau.size)), J=np.array(Js), effort=np.array(Es),
            delta_hat=np.array(Ds) if Ds else np.zeros((0, self.cl.n_params)), mes_state=np.array(Ss),
            delta_hat_next=np.asarray(dh, dtype=float), fault=fault,
            timing=(("build_s", self.build_time), ("run_s", run_time)),
        )


#: An estimate this many times (1 + its start or |Delta|) is the estimator's divergence (the fault's hint says so).
ESTIMATE_BLOWUP = 1e3


def _fault_kind(msg: str, what: str) -> str:
    """The kind of a fault from the cycle's message and where :meth:`Simulator._locate` found it."""
    if what == "divergence" or "diverg" in msg:
        return "divergence"
    if what == "cost" or msg.startswith("non-finite cost") or msg.startswith("non-finite control effort"):
        return "non-finite cost"
    if what == "state" or msg.startswith("non-finite state") or "NaN or Inf detected" in msg:
        return "non-finite state"
    return "integrator failure"


def _short(exc: Exception) -> str:
    text = str(exc)
    for key in ("CV_TOO_MUCH_WORK", "CV_CONV_FAILURE", "CV_ERR_FAILURE", "rootfinder process failed",
                "NaN detected", "Evaluation failed"):
        if key in text:
            return key if key != "rootfinder process failed" else "implicit step: rootfinder (Newton) failed"
    return " ".join(text.split())[-200:]


def simulate(result, scenario: Scenario, iterations: Optional[int] = None,
             progress: Optional[bool] = None) -> SimulationResult:
    """Simulate ``scenario`` on the design ``result`` (build the integrator once, run the iterations).

    Parameters
    ----------
    result : DesignResult
        The design (:func:`esiac_sym.design`); its reference must be symbolic.
    scenario : Scenario
        The true plant and the learning run.
    iterations : int, optional
        Default ``scenario.iterations``.
    progress : bool, optional
        tqdm progress bar; default only when stderr is a TTY.

    Returns
    -------
    SimulationResult
        With ``fault`` set when the run ended early.

    Raises
    ------
    DesignError
        The scenario does not fit the design.

    Examples
    --------
    The same for a model file's design (``es.load_model_file(...)``, then
    ``es.design(mf.system, mf.design)`` and ``mf.design.scenarios[0]``, e.g.
    ``examples/manipulator_time_varying.py``); here README's pendulum:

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
    >>> sim = es.simulate(res, res.spec.scenarios[0], iterations=3)
    >>> sim.iterations, sim.X.shape, sim.fault is None  # N x n x samples
    (3, (3, 2, 401), True)
    >>> round(float(sim.J[0]), 4), sim.delta_hat[:, 0].round(4).tolist()
    (0.7311, [0.0, 0.6293, 0.2209])
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be an esiac_sym Scenario, got {type(scenario).__name__}")
    return Simulator(result, scenario).run(iterations, progress)
