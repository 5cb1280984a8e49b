"""Verification stage: a campaign's samples run, one record each (what a worker builds once and runs).

Each sample runs all the scenario's iterations. A scenario integrated with
fixed-step RK4 runs as one compiled function per cycle that integrates the loop
and evaluates the ISS certificate (``bound - dV/dt``), the output error and the
true ``Delta`` at every sample of the grid (:func:`_fused_cycle`); any other
integrator runs the scenario's :class:`~esiac_sym.verify.simulate.Simulator`
and the same probe compiled. The record (:meth:`CampaignRunner.run`) holds ``J``,
the estimate error and the worst ISS margin per iteration, the iteration from
which the estimate error stays below the threshold, the criteria's outcomes and
the failure kind (``fault``, ``divergence`` or ``criterion``).
"""

from __future__ import annotations

import inspect
import logging
import math
from dataclasses import dataclass, field
from typing import Dict, Mapping, Optional, Tuple

import casadi as ca
import numpy as np

from ...errors import DesignError, SimulationError
from ...model.expressions import model_parameters
from ...codegen.build import host_compiler
from ...codegen import compile_cache as jit_mod
from .spec import Campaign, campaign_quantities, defaults, sample_values
from ..closed_loop import SampleInputs
from ..verification import ScenarioMetrics
from ..closed_loop import scenario_design
from ..scenario import EstimateError, Scenario
from ..simulate import DIVERGENCE, InPlaceFunction, Simulator

__all__ = ["CampaignRunner", "SampleRun", "MAX_SUBSTEPS"]

_log = logging.getLogger(__name__)

#: Most RK4 steps per sample interval the fused cycle unrolls (more: the scenario's Simulator).
MAX_SUBSTEPS = 16


@dataclass(frozen=True)
class SampleRun:
    """One sample's run: its record (JSON-ready) and, for a single re-run, its first and last cycle."""

    record: dict
    tau: np.ndarray = field(repr=False)
    X_first: Optional[np.ndarray] = field(default=None, repr=False)
    X_last: Optional[np.ndarray] = field(default=None, repr=False)
    delta_hat: Optional[np.ndarray] = field(default=None, repr=False)


def _threshold(campaign: Campaign, scenario: Scenario) -> Optional[float]:
    if campaign.threshold is not None:
        return float(campaign.threshold)
    for c in list(scenario.criteria) + [cl.check for cl in scenario.claims]:
        if isinstance(c, EstimateError):
            return float(c.value)
    return None


def _selection(system) -> Optional[np.ndarray]:
    """``S`` with ``h(x) = S x`` when the outputs are a selection of states; None otherwise."""
    Jh = ca.jacobian(system.h, system.x)
    if not Jh.is_constant():
        return None
    S = np.array(ca.DM(ca.evalf(Jh)))
    ok = np.all((S == 0) | (S == 1)) and np.all(S.sum(axis=1) == 1)
    return S if ok and np.allclose(np.array(ca.evalf(ca.substitute(system.h, system.x, ca.DM.zeros(system.n)))), 0) \
        else None


def _probe_lite(cl, n: int) -> Tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """Symbols ``(x, tau, ext, t0)`` and the per-sample probe ``[margin, scale, |e|_inf, Delta, |u|_inf]``."""
    x, tau, t0 = ca.SX.sym("x", n), ca.SX.sym("tau"), ca.SX.sym("t0")
    ext = ca.SX.sym("ext", cl.n_params + cl.n_extra)
    o = dict(zip(cl.probe.name_out(), cl.probe(x, tau, ext, t0)))
    vdot, bound = o["vdot"], o["bound"]
    out = ca.vertcat(bound - vdot, ca.fmax(1.0, ca.fmax(ca.fabs(vdot), ca.fabs(bound))), ca.mmax(ca.fabs(o["e"])),
                     o["delta"], ca.mmax(ca.fabs(o["u"])))
    return x, tau, ext, t0, out


def _fused_cycle(cl, n: int, tau: np.ndarray, substeps: int) -> ca.Function:
    """``(x0 aug, P, t0) -> (X aug on the grid, probe on the grid)``: RK4 (``substeps`` per interval) with the probe.

    ``P`` has one column per sample interval: ``[delta_hat; theta; v]`` of that interval. The probe at
    sample ``j`` uses the column of the interval that starts there (the last sample: the last column).
    """
    dae = cl.dae
    ode = ca.Function("ode", [dae["x"], dae["p"], dae["t"]], [dae["ode"]])
    x, tt, ext, t0, pr = _probe_lite(cl, n)
    probe = ca.Function("probe_lite", [x, tt, ext, t0], [pr])
    xa, tv = ca.SX.sym("xa", n + 2), ca.SX.sym("tv", 2)  # tv = [tau_j, t0]
    dt = float(tau[1] - tau[0])
    h = dt / substeps
    p = ca.vertcat(ext, tv[1], 0.0)  # tau0 = 0: the integrator's time is tau itself
    xs, t = xa, tv[0]
    for _ in range(substeps):
        k1 = ode(xs, p, t)
        k2 = ode(xs + h / 2 * k1, p, t + h / 2)
        k3 = ode(xs + h / 2 * k2, p, t + h / 2)
        k4 = ode(xs + h * k3, p, t + h)
        xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t + h
    outs = ca.cse(ca.vertcat(xs, probe(xa[:n], tv[0], ext, tv[1])))
    step = ca.Function("campaign_step", [xa, tv, ext], [outs[:n + 2], outs[n + 2:]])
    S = tau.size
    acc = step.mapaccum("campaign_steps", S - 1)
    X0, P, T0 = ca.MX.sym("x0", n + 2), ca.MX.sym("P", ext.numel(), S - 1), ca.MX.sym("t0")
    TV = ca.vertcat(ca.DM(tau[:-1]).T, ca.repmat(T0, 1, S - 1))
    Xs, PRs = acc(X0, TV, P)
    last = probe(Xs[:n, -1], float(tau[-1]), P[:, -1], T0)
    return ca.Function("campaign_cycle", [X0, P, T0], [ca.horzcat(X0, Xs), ca.horzcat(PRs, last)],
                       ["x0", "P", "t0"], ["X", "probe"])


class CampaignRunner:
    """What one worker builds once for a campaign: the scenario's design, the closed loop with the sample
    inputs, its compiled cycle; :meth:`run` runs sample ``i``.

    Raises
    ------
    DesignError
        The campaign does not fit the design (unknown scenario, keys, sizes, a plant that fails to build).
    """

    def __init__(self, result, campaign: Campaign):
        scen = {s.name: s for s in result.spec.scenarios}
        if campaign.scenario not in scen:
            raise DesignError(f"Campaign {campaign.name}: no scenario {campaign.scenario!r} (the design has "
                              f"{', '.join(scen) or 'none'})")
        self.campaign, self.scenario = campaign, scen[campaign.scenario]
        self.result = res = scenario_design(result, self.scenario)
        system = res.system
        n, npar = system.n, res.controller.n_params
        for prefix, fn in (("plant", campaign.plant), ("delta", campaign.delta)):
            args = (list(defaults(fn, f"Campaign {campaign.name}: {prefix}"))[1 if prefix == "delta" else 0:] if fn
                    else [])
            for k in campaign.vary:
                if k.startswith(prefix + ".") and k.split(".", 1)[1] not in args:
                    raise DesignError(f"Campaign {campaign.name}: {prefix}() has no argument {k.split('.', 1)[1]!r} "
                                      f"(it has {', '.join(args) or 'none'})")
        self.plant_names = [k.split(".", 1)[1] for k in campaign.vary if k.startswith("plant.")]
        self.delta_names = [k.split(".", 1)[1] for k in campaign.vary if k.startswith("delta.")]
        self.n_const = npar if "delta" in campaign.vary else 0  # a constant true Delta: the last theta entries
        nnamed = len(self.plant_names) + len(self.delta_names)
        theta = ca.SX.sym("theta", nnamed + self.n_const)
        sym = {nm: theta[i] for i, nm in enumerate(self.plant_names + self.delta_names)}
        self.theta = theta
        self.plant_system = plant_sys = self._plant(sym) if campaign.plant is not None else None
        dd = defaults(campaign.delta, f"Campaign {campaign.name}: delta") if campaign.delta is not None else {}
        kw = {k: sym[k] if k in self.delta_names else v for k, v in list(dd.items())[1:]}

        def delta_fn(t):  # the true Delta: a constant of theta, or the family at theta
            return theta[nnamed:] if self.n_const else campaign.delta(t, **kw)

        self.noise_keys = [k for k in campaign.vary if k in ("noise.x", "noise.y")]
        self.S_y = _selection(system) if "noise.y" in campaign.vary else None
        if "noise.y" in campaign.vary and self.S_y is None:
            raise DesignError(f"Campaign {campaign.name}: noise.y needs outputs that are states (y = S x); the "
                              "controller reads the state: vary noise.x")
        sample = SampleInputs(theta=theta, system=plant_sys, delta=delta_fn if (self.n_const or dd) else None,
                              noise=bool(self.noise_keys))
        self.theta_nominal = self._theta_nominal()
        if not np.all(np.isfinite(self.theta_nominal[:nnamed])):
            bad = [nm for nm, v in zip(self.plant_names + self.delta_names, self.theta_nominal) if not np.isfinite(v)]
            raise DesignError(f"Campaign {campaign.name}: argument(s) {', '.join(bad)} need a number as default (the "
                              "design model's value)")
        extra = np.concatenate([self.theta_nominal, np.zeros(n if sample.noise else 0)])
        # a fixed-step RK4 scenario runs as the fused cycle below: its integrator is not compiled (any other is, as
        # in --verify)
        rk4 = self.scenario.integrator.method == "rk4"
        self.sim = Simulator(res, self.scenario, jit=False if rk4 else None, sample=sample, extra=extra)
        cl = self.cl = self.sim.cl
        self.x0 = np.array(cl.x0)
        d0 = None
        if self.scenario.delta is not None and not callable(self.scenario.delta):
            d0 = np.asarray(self.scenario.delta, float).ravel()
        self.quantities = campaign_quantities(campaign, res, self.scenario, self.x0, d0)
        self.sizes = {k: (n if k in ("x0", "dx0", "noise.x") else npar if k == "delta" else
                          system.m if k == "noise.y" else 1) for k in campaign.vary}
        if "delta" in campaign.vary and npar == 0:
            raise DesignError(f"Campaign {campaign.name}: vary delta, but the design estimates no parameters")
        self.threshold = _threshold(campaign, self.scenario)
        info, dt = self.sim.info, float(self.sim.tau[1] - self.sim.tau[0])
        ratio = dt / info.step if info.method == "rk4" and info.step else 0.0
        self.fused = info.method == "rk4" and abs(ratio - round(ratio)) < 1e-9 and 1 <= round(ratio) <= MAX_SUBSTEPS
        if sample.noise and not self.fused:
            raise DesignError(f"Campaign {campaign.name}: noise.x and noise.y need a scenario integrated with "
                              f"fixed-step RK4; {self.scenario.name} uses {info.method}")
        if self.fused:
            fn = _fused_cycle(cl, n, self.sim.tau, int(round(ratio)))
            self.how = f"fused RK4 cycle (step {info.step:.3g} s) with the ISS probe at every sample, compiled"
        else:
            if rk4:  # RK4 whose step does not divide the sample interval evenly: the Simulator, compiled
                self.sim = Simulator(res, self.scenario, sample=sample, extra=self.sim.extra)
            x, tt, ext, t0, pr = _probe_lite(cl, n)
            S = self.sim.tau.size
            fn = ca.Function("campaign_probe", [x, tt, ext, t0], [pr]).map(S)
            self.how = f"{self.sim.info.method} cycle (the scenario's Simulator) and the ISS probe, compiled"
        cc = host_compiler()
        compiled = jit_mod.compile_function(fn, cc)[0] if cc else None
        self.fn = InPlaceFunction(compiled if compiled is not None else fn)
        self.plant_difference = self._nominal_difference()
        self._weights = None

    # -- building -------------------------------------------------------------------------------------------
    def _plant(self, sym):
        camp = self.campaign
        args = defaults(camp.plant, f"Campaign {camp.name}: plant")
        missing = [k for k, v in args.items() if v is inspect.Parameter.empty and k not in sym]
        if missing:
            raise DesignError(f"Campaign {camp.name}: plant() argument(s) {', '.join(missing)} have no default (the "
                              "design model's value) and are not varied")
        kw = {k: sym.get(k, v) for k, v in args.items() if k in sym or v is not inspect.Parameter.empty}
        try:
            with model_parameters(self.theta):
                out = camp.plant(**kw)
        except Exception as exc:  # noqa: BLE001 - user code
            raise DesignError(f"Campaign {camp.name}: plant(...) raised {type(exc).__name__}: {exc}") from None
        sys_ = getattr(out, "system", out)
        if not all(hasattr(sys_, a) for a in ("f", "g", "x")) or sys_.n != self.result.system.n \
                or sys_.p != self.result.system.p:
            raise DesignError(f"Campaign {camp.name}: plant(...) must return a System with n = "
                              f"{self.result.system.n} states and {self.result.system.p} inputs like the design model")
        return sys_

    def _theta_nominal(self) -> np.ndarray:
        """The design model's parameters and the scenario's Delta (at t = 0 when it varies in time)."""
        vals = []
        for prefix, names, fn in (("plant", self.plant_names, self.campaign.plant),
                                  ("delta", self.delta_names, self.campaign.delta)):
            d = defaults(fn, prefix) if fn else {}
            for nm in names:
                v = d.get(nm)
                vals.append(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan)
        if self.n_const:
            d = self.scenario.delta
            d0 = np.zeros(self.n_const) if d is None else \
                np.array(ca.evalf(ca.DM(d(0.0)) if callable(d) else ca.DM(np.asarray(d, float)))).ravel()
            vals.extend(d0)
        return np.array(vals, dtype=float)

    def _nominal_difference(self) -> Optional[float]:
        """Largest difference of ``f`` and ``g`` between the plant at its nominal parameters and the design model
        (relative, at 32 states of the domain); None without a plant or with a parameter without a default."""
        ps = self.plant_system
        if ps is None or not np.all(np.isfinite(self.theta_nominal)):
            return None
        from ...synthesis.lie import LinearizationOptions, sample_domain

        d = self.result.system
        X = sample_domain(*d.domain,
                          LinearizationOptions(random_points=32, grid_points=1, max_corners=1, seed=3))[:, -32:]
        true = ca.Function("true", [ps.x, self.theta], [ca.vec(ps.f), ca.vec(ps.g)])
        model = ca.Function("model", [d.x], [ca.vec(d.f), ca.vec(d.g)])
        worst = 0.0
        for j in range(X.shape[1]):
            for a, b in zip(true(X[:, j], self.theta_nominal), model(X[:, j])):
                a, b = np.array(a).ravel(), np.array(b).ravel()
                worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)), initial=0.0)))
        return worst

    # -- one sample ------------------------------------------------------------------------------------------
    def values(self, index: int) -> Dict[str, np.ndarray]:
        return sample_values(self.campaign, index, self.sizes)

    def params(self, values: Mapping[str, np.ndarray]) -> Dict[str, float]:
        return {q.name: float(values[q.key][q.entry]) for q in self.quantities}

    def _setup(self, values):
        n = self.result.system.n
        theta = self.theta_nominal.copy()
        names = self.plant_names + self.delta_names
        for key, v in values.items():
            if key.startswith(("plant.", "delta.")):
                theta[names.index(key.split(".", 1)[1])] = float(v[0])
            elif key == "delta":
                theta[len(names):] = v
        x0 = self.x0.copy()
        if "x0" in values:
            x0 = values["x0"].copy()
        elif "dx0" in values:
            x0 = x0 + values["dx0"]
        std = np.zeros(n)
        if "noise.x" in values:
            std = np.abs(values["noise.x"])
        elif "noise.y" in values:
            std = self.S_y.T @ np.abs(values["noise.y"])
        return theta, x0, std

    def run(self, index: int, keep: bool = False) -> SampleRun:
        """Run sample ``index`` (all the scenario's iterations); a fault ends it and is recorded, not raised."""
        values = self.values(index)
        theta, x0, std = self._setup(values)
        cl, res, sim = self.cl, self.result, self.sim
        npar, n, N = cl.n_params, res.system.n, self.scenario.iterations
        tau = sim.tau
        noise = np.random.default_rng([self.campaign.seed, index, 1])
        sJ = float(abs(values["noise.J"][0])) if "noise.J" in values else 0.0
        mes = res.mes
        dh = np.asarray(mes.initial_delta_hat, float) if mes is not None else np.zeros(npar)
        state = np.asarray(mes.initial_state, float) if mes is not None else np.zeros(0)
        if mes is not None and mes.kind == "continuous":
            dh = np.array(mes.output(0.0, state)).ravel()
        extra = np.concatenate([theta, np.zeros(n if self.noise_keys else 0)])
        sim.set_sample(extra, x0)
        S = tau.size
        # preallocated: a cycle allocates (almost) nothing, which matters where malloc trims its heap on every free
        # (Dask's workers set MALLOC_TRIM_THRESHOLD_ = 64 KiB)
        Js, errs, margins, scales = np.zeros(N), np.zeros(N), np.zeros((N, S)), np.zeros((N, S))
        einf, dhs = np.zeros(N), np.zeros((N, npar))
        fault, failure, X_first, X_last, done = None, None, None, None, 0
        for k in range(N):
            try:
                X, J, dtrue, pr = self._cycle(k, dh, theta, x0, std, noise)
            except SimulationError as exc:
                msg = str(exc)
                fault, failure = f"iteration {k}: {msg}", "divergence" if "diverg" in msg else "fault"
                break
            Js[k] = J
            errs[k] = float(np.linalg.norm(dh - dtrue)) if npar else 0.0
            margins[k], scales[k], einf[k], dhs[k] = pr[0], pr[1], pr[2].max(), dh
            done = k + 1
            if keep:
                X_first = X.copy() if X_first is None else X_first
                X_last = X.copy()
            Jm = J + sJ * float(noise.standard_normal()) if sJ else J
            try:
                state, nxt = sim.mes_next(k, Jm, state, dh)
                if not (np.all(np.isfinite(state)) and np.all(np.isfinite(nxt))):
                    raise SimulationError("non-finite estimator state or estimate")
            except (RuntimeError, SimulationError) as exc:
                fault, failure = f"iteration {k}: estimator failure: {' '.join(str(exc).split())[-160:]}", "fault"
                break
            dh = np.asarray(nxt, float)
        d = done
        record = self._record(index, values, Js[:d], errs[:d], margins[:d], scales[:d], einf[:d], dhs[:d], fault,
                              failure)
        return SampleRun(record, tau, X_first, X_last, dhs[:d].copy())

    def _cycle(self, k, dh, theta, x0, std, noise):
        """Cycle ``k``: views of the state on the grid and of the probe (valid until the next cycle), J, mean Delta."""
        cl, sim = self.cl, self.sim
        n, npar, S = self.result.system.n, cl.n_params, sim.tau.size
        ext = np.concatenate([dh, theta])
        if self.fused:
            f = self.fn
            f.ins[0][:n] = x0
            f.ins[0][n:] = 0.0
            P = f.ins[1].reshape(S - 1, ext.size + (n if self.noise_keys else 0))  # column-major: rows are columns
            P[:, :ext.size] = ext
            if self.noise_keys:
                P[:, ext.size:] = std * noise.standard_normal((S - 1, n))
            f.ins[2][0] = k * cl.t_f
            status = f()
            Xa = f.outs[0].reshape(S, n + 2).T
            pr = f.outs[1].reshape(S, -1).T
            if status != 0:
                raise SimulationError(f"integrator stopped (status {status}): NaN or Inf in the closed loop")
        else:
            Xfull, J, E = sim.cycle(k, dh)  # raises SimulationError on non-finite values and divergence
            Xa = np.vstack([Xfull, np.zeros((2, S))])
            Xa[n:, -1] = J, E
            f = self.fn
            f.ins[0][:] = Xfull.T.ravel()
            f.ins[1][:] = sim.tau
            f.ins[2][:] = np.tile(np.concatenate([ext, np.zeros(cl.n_extra - theta.size)]), S)
            f.ins[3][:] = k * cl.t_f
            f()
            pr = f.outs[0].reshape(S, -1).T
        X, q = Xa[:n], Xa[n:, -1]
        big = max(X.max(), -X.min())  # NaN when any entry is NaN; no temporary array
        if not np.isfinite(big):
            raise SimulationError("non-finite state")
        if not np.all(np.isfinite(q)):
            raise SimulationError("non-finite cost J")
        if big > DIVERGENCE:
            raise SimulationError(f"diverged: |x| reached {big:.3g}")
        if self._weights is None:  # the trapezoid rule over the grid, divided by t_f: the cycle's mean
            w = np.zeros(S)
            w[1:] += 0.5 * np.diff(sim.tau)
            w[:-1] += 0.5 * np.diff(sim.tau)
            self._weights = w / cl.t_f
        dtrue = pr[3:3 + npar] @ self._weights
        return X, float(q[0]), dtrue, pr

    def _record(self, index, values, Js, errs, margins, scales, einf, dhs, fault, failure) -> dict:
        N = len(Js)
        tau = self.sim.tau
        npar = self.cl.n_params
        e = np.asarray(errs)
        S = tau.size
        margin = np.asarray(margins) if N else np.zeros((0, S))
        metrics = ScenarioMetrics(
            tau=tau, J=np.asarray(Js), J_sampled=np.zeros(N), effort=np.zeros(N),
            delta_hat=np.asarray(dhs) if N else np.zeros((0, npar)), delta_true=np.zeros((N, npar)), estimate_error=e,
            iss_margin=margin, iss_scale=np.asarray(scales) if N else np.zeros((0, S)),
            iss_worst_per_iteration=margin.min(axis=1) if N else np.zeros(0), vdot_consistency=float("nan"),
            max_output_error=np.asarray(einf), rms_output_error=np.zeros(N), z_l2=np.zeros(N), u_max=np.zeros(N),
            u_total_variation=np.zeros(N), w_switch_rate=np.zeros(N), domain_exit_fraction=0.0,
            xi=np.zeros((0, 0, 0)), xi_ref=np.zeros((0, 0, 0)), delta_true_samples=np.zeros((0, 0, 0)))
        checks = [c.evaluate(metrics) for c in self.scenario.criteria]
        passed_checks = all(c.passed is not False for c in checks)
        if failure is None and not passed_checks:
            failure = "criterion"
        conv = None
        if self.threshold is not None and npar and N:
            above = np.flatnonzero(~(e <= self.threshold))
            conv = 0 if above.size == 0 else (int(above[-1]) + 1 if above[-1] + 1 < N else None)
        worst = margin.min(axis=1) if N else np.zeros(0)
        return {
            "index": int(index), "params": self.params(values), "iterations": N,
            "J": [float(v) for v in Js], "estimate_error": [float(v) for v in errs] if npar else [],
            "iss_worst": [float(v) for v in worst], "iss_worst_margin": float(worst.min()) if N else None,
            "converged_at": conv, "final_error": float(e[-1]) if N and npar else None,
            "final_J": float(Js[-1]) if N else None, "passed": failure is None, "failure": failure, "fault": fault,
            "checks": [{"name": c.name, "passed": c.passed, "measured": c.measured, "expected": c.expected}
                       for c in checks],
        }

    def spec(self) -> dict:
        """What every worker agrees on (the folder's ``campaign.json``)."""
        return {"quantities": [q.to_dict() for q in self.quantities], "threshold": self.threshold,
                "iterations": self.scenario.iterations, "n_params": self.cl.n_params,
                "criteria": [type(c).__name__ for c in self.scenario.criteria], "how": self.how,
                "plant_nominal_difference": self.plant_difference}
