"""Estimator analysis, step 1: the cycle cost ``J(Delta_hat)`` for a constant estimate, its gradient and Hessian.

The MES sees the closed loop only through ``J(k)``, the cost of cycle ``k``
(eq. ``cost``) run with the estimate ``Delta_hat(k)``. Held constant over a
cycle, the estimate makes ``J`` a plain function of ``Delta_hat`` (and, for a
time-varying ``Delta(t)`` in global time, of the cycle ``k``):
:class:`CycleCost` evaluates it with the scenario's own integrator (the same
numbers the learning run sees) and differentiates it:

* a smooth closed loop (Case 1, a boundary layer, the certainty-equivalence
  law): gradient and Hessian by CasADi's sensitivities through a CVODES
  integration of the cycle (forward-over-adjoint; ``rtol = 1e-10``), exact
  to the integrator's tolerance;
* the exact ``sign`` of eq. ``case2``: the law has no derivative where the
  loop slides (CasADi would differentiate ``sign`` as 0, which is wrong across
  the switching surface), so central differences of the cycle cost with the
  step ``h`` stated in the result (default ``5e-2 max(1, |Delta|)``: the
  chattering RK4 cost moves by about 1e-6 relative, a smaller step measures
  that noise).

:meth:`CycleCost.input_gram` is the input sensitivity Gram matrix ``int
(du/dDelta_hat)' (du/dDelta_hat) dtau`` along a cycle (AD of the law, exact
for the ``sign`` law too): a direction it maps to zero changes neither ``u``
nor, to first order, the trajectory, so ``Delta_hat`` is not identifiable
along it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from ..numbers import round_sig
from ..errors import SimulationError
from ..verify.scenario import Scenario
from ..verify.simulate import Simulator

__all__ = ["CostDerivatives", "CycleCost", "FD_STEP_FRACTION", "cycle_mean_delta"]

#: Default central-difference step for a law without derivative, as a fraction of max(1, |Delta|).
FD_STEP_FRACTION = 5e-2
#: CVODES tolerances of the sensitivity integration.
AD_RTOL, AD_ATOL = 1e-10, 1e-12


def cycle_mean_delta(cl, tau: np.ndarray, k: int, time: str = "global") -> np.ndarray:
    """The true parameters of cycle ``k``: ``Delta(t)`` averaged over the cycle (trapezoid on the samples ``tau``)."""
    t0 = k * cl.t_f if time == "global" else 0.0
    vals = np.array(cl.delta_true.map(tau.size)(t0 + tau)).reshape(cl.n_params, tau.size)
    w = np.diff(tau)
    return (0.5 * (vals[:, 1:] + vals[:, :-1]) * w).sum(axis=1) / (tau[-1] - tau[0])


@dataclass(frozen=True)
class CostDerivatives:
    """``J``, its gradient and Hessian with respect to ``Delta_hat`` at one estimate and cycle."""

    delta_hat: Tuple[float, ...]
    cycle: int
    J: float
    gradient: Tuple[float, ...]
    hessian: Tuple[Tuple[float, ...], ...]
    method: str
    step: Optional[float] = None

    @property
    def H(self) -> np.ndarray:
        return np.array(self.hessian, dtype=float)

    @property
    def g(self) -> np.ndarray:
        return np.array(self.gradient, dtype=float)


class CycleCost:
    """``J(Delta_hat)`` of one cycle of ``scenario`` for a constant estimate (see the module docstring).

    Parameters
    ----------
    result : DesignResult
        The design the scenario runs (its ``variant`` design already applied).
    scenario : Scenario
    simulator : Simulator, optional
        Reuse an existing one (its integrator and JIT).
    fd_step : float, optional
        Central-difference step for a law without derivative.
    """

    def __init__(self, result, scenario: Scenario, simulator: Optional[Simulator] = None,
                 fd_step: Optional[float] = None):
        self.result, self.scenario = result, scenario
        self.sim = simulator if simulator is not None else Simulator(result, scenario)
        cl = self.sim.cl
        self.n_params = cl.n_params
        self.t_f = cl.t_f
        self.smooth = not cl.exact_sign
        scale = max(1.0, float(np.linalg.norm(self.true_delta(0))))
        # rounded to 6 digits: the step sets the cycles run, which must be the same on every machine
        self.fd_step = float(fd_step) if fd_step is not None else round_sig(FD_STEP_FRACTION * scale)
        self._ad = self._jg = self._du = None
        self.evaluations = 0

    # -- values ---------------------------------------------------------------------------------------------
    def J(self, delta_hat, k: int = 0) -> float:
        """The cost of cycle ``k`` run with the constant ``delta_hat`` (the scenario's integrator)."""
        self.evaluations += 1
        return self.sim.cycle(k, np.asarray(delta_hat, dtype=float))[1]

    def true_delta(self, k: int = 0) -> np.ndarray:
        """The true parameters of cycle ``k``: ``Delta(t)`` averaged over the cycle (trapezoid on the samples)."""
        return cycle_mean_delta(self.sim.cl, self.sim.tau, k, self.scenario.time)

    # -- derivatives ----------------------------------------------------------------------------------------
    def _ad_function(self) -> ca.Function:
        if self._ad is None:
            cl = self.sim.cl
            nx = len(cl.x0)
            integ = ca.integrator("cost_ad", "cvodes", cl.dae, 0.0, [cl.t_f],
                                  {"reltol": AD_RTOL, "abstol": AD_ATOL, "max_num_steps": 200000,
                                   "disable_internal_warnings": True})
            dh, t0 = ca.MX.sym("delta_hat", cl.n_params), ca.MX.sym("t0")
            xf = integ(x0=ca.DM(list(cl.x0) + [0.0, 0.0]), p=ca.vertcat(dh, t0, 0.0))["xf"]
            J = xf[nx]
            H, g = ca.hessian(J, dh)
            self._ad = ca.Function("cost_derivatives", [dh, t0], [J, g, H], ["delta_hat", "t0"], ["J", "g", "H"])
            # J and its gradient alone (one adjoint sweep), for the minimization
            self._jg = ca.Function("cost_gradient", [dh, t0], [J, ca.gradient(J, dh)])
        return self._ad

    def value_and_gradient(self, delta_hat, k: int = 0) -> Tuple[float, np.ndarray]:
        """``(J, dJ/dDelta_hat)`` of the smooth law by one adjoint sensitivity integration (CVODES)."""
        if self._jg is None:
            self._ad_function()
        try:
            J, g = self._jg(np.asarray(delta_hat, dtype=float), k * self.t_f)
        except RuntimeError as exc:
            raise SimulationError(f"sensitivity integration failed: {' '.join(str(exc).split())[-160:]}") from None
        self.evaluations += 1
        return float(J), np.array(g).ravel()

    def derivatives(self, delta_hat, k: int = 0) -> CostDerivatives:
        """Gradient and Hessian of ``J`` at ``delta_hat`` (AD when the law is smooth, else central differences).

        Raises
        ------
        SimulationError
            A cycle failed (the integrator, a divergence).
        """
        d = np.asarray(delta_hat, dtype=float).ravel()
        if self.smooth:
            t0 = k * self.t_f
            try:
                J, g, H = self._ad_function()(d, t0)
            except RuntimeError as exc:
                raise SimulationError(f"sensitivity integration failed at delta_hat = {d.tolist()}: "
                                      f"{' '.join(str(exc).split())[-160:]}") from None
            H = np.array(H)
            H = 0.5 * (H + H.T)
            J0 = self.J(d, k)  # the scenario integrator's value, as the learning run sees it
            return CostDerivatives(tuple(d), k, J0, tuple(np.array(g).ravel()), tuple(map(tuple, H)),
                                   f"CasADi sensitivities (forward over adjoint) through CVODES, rtol {AD_RTOL:g}")
        return self.central(d, k)

    def central(self, delta_hat, k: int = 0, step: Optional[float] = None) -> CostDerivatives:
        """Central differences of the cycle cost: ``2 n^2 + 1`` cycles, step ``h`` (default ``fd_step``)."""
        d = np.asarray(delta_hat, dtype=float).ravel()
        h = self.fd_step if step is None else float(step)
        n = d.size
        E = np.eye(n) * h
        J0 = self.J(d, k)
        Jp = np.array([self.J(d + E[i], k) for i in range(n)])
        Jm = np.array([self.J(d - E[i], k) for i in range(n)])
        g = (Jp - Jm) / (2 * h)
        H = np.diag((Jp - 2 * J0 + Jm) / h ** 2)
        for i in range(n):
            for j in range(i + 1, n):
                v = (self.J(d + E[i] + E[j], k) - self.J(d + E[i] - E[j], k) - self.J(d - E[i] + E[j], k)
                     + self.J(d - E[i] - E[j], k)) / (4 * h ** 2)
                H[i, j] = H[j, i] = v
        why = "the exact sign has no derivative in sliding mode" if not self.smooth else "requested"
        return CostDerivatives(tuple(d), k, J0, tuple(g), tuple(map(tuple, H)),
                               f"central differences of the cycle cost, step h = {h:.3g} ({why})", step=h)

    def input_gram(self, delta_hat, k: int = 0) -> np.ndarray:
        """``int (du/dDelta_hat)' (du/dDelta_hat) dtau`` along the cycle run with ``delta_hat`` (AD of the law).

        A direction ``v`` with ``du/dDelta_hat v = 0`` at every sample changes neither ``u`` nor, to first
        order, the trajectory: ``Delta_hat`` is not identifiable along it. Exact for a law with no
        derivative too (``sign`` enters as a factor; ``||Delta_hat||`` is differentiable away from 0).
        """
        d = np.asarray(delta_hat, dtype=float).ravel()
        sim, res = self.sim, self.result
        if self._du is None:
            x = res.system.x
            yd = ca.SX.sym("yd", res.reference.size)
            dh = ca.SX.sym("delta_hat", self.n_params)
            u = res.controller.controller(x, yd, dh)
            self._du = ca.Function("du_ddelta", [x, yd, dh], [ca.jacobian(u, dh)])
        X, _, _ = sim.cycle(k, d)
        self.evaluations += 1
        YD = np.array(res.reference.generator.map(sim.tau.size)(sim.tau[None, :]))
        G = np.zeros((d.size, d.size))
        w = np.gradient(sim.tau)  # trapezoid weights up to the end points
        w[0], w[-1] = w[0] / 2, w[-1] / 2
        du = self._du.map(sim.tau.size)(X, YD, np.tile(d[:, None], (1, sim.tau.size)))
        Jm = np.array(du)  # p x (n_params * S): one p x n_params block per sample
        for j in range(sim.tau.size):
            B = Jm[:, j * d.size:(j + 1) * d.size]
            G += w[j] * (B.T @ B)
        return G
