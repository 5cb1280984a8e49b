"""Design stage, step 3b': the averaged map of every MES estimator (issue 12, section 3).

Notation: ``theta_i = omega_i t_f`` (rad per iteration), ``J(k)`` the cost of
cycle ``k``, run with ``D^(k)``; ``g = dJ/dDelta`` at the estimate's mean.
The averaged statement of a plain variant is "mean step of parameter ``i``
per iteration ``= -c_i g_i``": ``c_i > 0`` descends, ``c_i <= 0`` climbs.

The averaging lemma used throughout
-----------------------------------
Write the oscillation of ``D^_i(k)`` about its mean as ``Re(P_i e^{j theta_i k})``
and the update of parameter ``i`` per unit of ``J`` as ``Re(Q_i e^{j theta_i k})``.
To first order ``J(k) = Jbar + sum_l g_l Re(P_l e^{j theta_l k})``, and the mean of
``Re(Q e^{j theta k}) Re(P e^{j theta k})`` over ``k`` is ``Re(Q conj(P)) / 2``;
the products of different frequencies average to zero when the sampled
frequencies are distinct and their sums miss every ``+-theta_k`` (the
conditions :func:`~esiac_sym.synthesis.estimator.mes.check_frequencies` checks). So
``c_i = -Re(Q_i conj(P_i)) / 2``. ``P_i = P0_i + P1_i Jbar`` holds two parts: the
dither and, in the paper's forms whose update is proportional to ``J`` itself
(not its variation), the *J-excursion*: the running sum of ``q(m) J(m)`` adds an
oscillation of amplitude ``|P1_i| Jbar``. That part correlates with the
demodulation too, so ``c_i(Jbar) = c0_i + c1_i Jbar`` (``gain``, ``gain_per_j``).
The same sum leaves a one-time offset of the mean at the start,
``start_offset + start_offset_per_j J(0)``. Sums used:
``sum_{m<k} cos(theta m) = 1/2 + sin(theta (k - 1/2)) / (2 sin(theta/2))`` and
``sum_{m<k} sin(theta m) = (cos(theta/2) - cos(theta (k - 1/2))) / (2 sin(theta/2))``,
with ``theta`` taken mod ``2 pi`` so that ``sin(theta/2) > 0``.

Eq. ``esa`` (:class:`DiscreteMES`)
    ``x(k+1) = x(k) + a t_f cos(theta k) J(k)``, ``D^(k+1) = x(k+1) - a cos(theta k)``: ``J(k)`` was
    produced with the dither ``-a cos(theta (k-1))`` but is demodulated with ``cos(theta k)`` (one
    step later). ``Q = a t_f``, ``P0 = -a e^{-j theta}``: ``c0 = a^2 t_f cos(theta) / 2`` -- it descends
    only where ``cos(omega_i t_f) > 0``. The sum of ``a t_f cos(theta m) Jbar`` gives
    ``P1 = -j a t_f e^{-j theta/2} / (2 sin(theta/2))`` (amplitude ``a t_f / (2 |sin(theta/2)|)`` per unit
    of ``J``), ``c1 = a^2 t_f^2 / 4``, and the start offset ``a t_f J(0) / 2`` of ``x``.
Discrete eq. ``esa_gen`` (:class:`DiscreteMESGen`)
    ``D(k+1) = D(k) + t_f (alpha sqrt(w) cos(theta k) - kappa sqrt(w) sin(theta k) J(k))``. The dither is
    the running sum: ``A sin(theta (k - 1/2))``, ``A = t_f alpha sqrt(w) / (2 sin(theta/2))``, plus the
    offset ``t_f alpha sqrt(w) / 2``; ``Q = j t_f kappa sqrt(w)``; the mean of ``sin(theta k) sin(theta k -
    theta/2)`` is ``cos(theta/2) / 2``: ``c0 = t_f^2 alpha kappa w cot(theta/2) / 4``, positive iff
    ``omega t_f mod 2 pi`` lies in ``(0, pi)``. The J term sums to ``t_f kappa sqrt(w) Jbar cos(theta (k -
    1/2)) / (2 sin(theta/2))`` (the J-excursion) and the start offset ``-t_f kappa sqrt(w) cot(theta/2)
    J(0) / 2``; ``c1 = t_f^2 kappa^2 w / 4``. This form's step is proportional to ``J`` itself, not to its
    variation: with ``J_*`` the cost at the optimum, the estimate keeps an oscillation of amplitude
    ``B J_* = t_f kappa sqrt(w) J_* / (2 sin(theta/2))`` besides the dither ``A``, and for a rate
    ``rho = c0 H`` their product is ``A B J_* = 2 rho J_* / (H sin(theta))``: a fast rate forces a large
    residual oscillation when ``J_*`` is not small, and when ``J`` is large the excursion dominates the
    dither (``c1 Jbar > c0`` once ``kappa Jbar > alpha cot(theta/2)``), so the step grows with ``J`` and a
    gain that converges near the optimum overshoots far from it. That is why the form cannot be tuned
    to converge fast.
Eq. ``mes`` (:class:`ContinuousMES`), sampled as the simulator runs it
    The state is integrated over the cycle with ``J(k)`` held; ``D^(k)`` is the output at ``k t_f``:
    ``x(k+1) = x(k) + (a/w) (sin(theta (k+1)) - sin(theta k)) J(k)``, ``D^(k) = x(k) - a cos(theta k)``.
    ``Q = -j (a/w) (e^{j theta} - 1)``, ``P0 = -a``: ``c0 = a^2 sin(theta) / (2 w)``. The J term telescopes
    to ``(a/w) Jbar sin(theta k)`` (bounded, no sum): ``P1 = -j a / w``, ``c1 = a^2 (1 - cos theta) /
    (2 w^2)``, no start offset.
Eq. ``esa_gen`` (:class:`ContinuousMESGen`), sampled
    ``D(k+1) = D(k) + (a/sqrt(w)) (sin(theta(k+1)) - sin(theta k)) + (k/sqrt(w)) (cos(theta(k+1)) -
    cos(theta k)) J(k)``: ``P0 = -j a / sqrt(w)`` (dither ``a / sqrt(w)``), ``Q = (k/sqrt(w)) (e^{j theta} -
    1)``: ``c0 = k a sin(theta) / (2 w)``; J-excursion ``(k/sqrt(w)) Jbar cos(theta k)``: ``P1 = k /
    sqrt(w)``, ``c1 = k^2 (1 - cos theta) / (2 w)``, start offset ``-(k/sqrt(w)) J(0)``.
Filtered ES (:class:`FilteredMES`, beyond the paper)
    The washout ``eta = J - jf``, ``jf(k+1) = jf(k) + h eta(k)``, is ``G_h(z) = (z - 1) / (z - 1 + h)``. With
    ``w = e^{j theta} - 1``, ``Re w = -|w|^2 / 2``, so ``Re G_h = Re(w conj(w + h)) / |w + h|^2 = (1 - h/2)
    |w|^2 / |w + h|^2 > 0`` for ``0 < h < 2``: no sign condition. ``D^(k) = th(k) + a sin(theta k)``, and
    ``eta sin(theta k)`` demodulates the dither that produced ``J(k)``: its mean is ``g_i = a_i Re
    G_h(theta_i) / 2`` times ``dJ/dDelta_i``. Averaged (``l`` the low-pass): ``xi(k+1) = (1 - l) xi(k) + l
    g .* grad J(th(k))``, ``th(k+1) = th(k) - gamma .* xi(k+1)``; at the low-pass steady state ``c_i =
    gamma_i a_i Re G_h(theta_i) / 2``. The washout removes ``Jbar``: no J-excursion.
Newton ES (:class:`NewtonMES`, beyond the paper)
    ``g`` tracks ``Re G_h(theta_i) dJ/dDelta_i`` (``M_i = (2/a_i) sin(theta_i k)``, as above). ``Hh`` tracks
    ``F .* H``: the ``a_i^2 H_ii sin^2`` term of ``J`` oscillates at ``2 theta_i`` and ``H_ij a_i a_j
    sin sin`` at ``theta_i -+ theta_j``, each through the washout at its own frequency, so ``F_ii = Re
    G_h(2 theta_i)`` and ``F_ij = (Re G_h(theta_i - theta_j) + Re G_h(theta_i + theta_j)) / 2``. The Riccati
    filter's equilibrium is ``Gam = Hh^{-1}``. Assumed here: the Riccati filter at that equilibrium,
    ``Gam = (F .* H)^{-1}`` (start it there with ``Gamma0``, or the first ``~1/r`` iterations differ).
    Averaged: ``g(k+1) = (1 - l) g(k) + l R H e(k)``, ``R = diag(Re G_h(theta_i))``, ``th(k+1) = th(k) -
    gamma Gam g(k+1)``. The effective gain matrix ``gamma (F .* H)^{-1} R H`` is ``gamma`` times nearly the
    identity; for a diagonal ``H`` it is ``diag(c_i)``, ``c_i = gamma Re G_h(theta_i) / Re G_h(2 theta_i)``
    (the ``gain`` reported).

The linear recursions (:meth:`AveragedMap.matrices`), around the minimizer of a quadratic cost
``J = e' H e / 2 + J_*``: plain variants ``e(k+1) = (I - C H) e(k)``, ``C = diag(c0 + c1 Jbar)``, stable
iff every eigenvalue ``mu`` of ``C H`` lies in ``(0, 2)``. Filtered and Newton, ``s = [e; xi]``
(``[e; g]``): ``xi+ = (1 - l) xi + l D H e``, ``e+ = e - K xi+`` (``K = diag(gamma)``, ``D = diag(g_i)``;
Newton ``K = gamma Gam``, ``D = R``). In the coordinates ``[e; K xi]`` it decouples along the
eigenvectors of ``K D H``; with ``mu`` an eigenvalue, ``z^2 - (2 - l - l mu) z + (1 - l) = 0``, and
Jury's test gives stability iff ``0 < mu < 2 (2 - l) / l``. :meth:`AveragedMap.step_bound` reports
``max mu l / (2 - l)``, so "stable iff < 2" holds for every variant (it is ``max mu`` at ``l = 1``).
``Jbar`` in :meth:`~AveragedMap.predict` is ``J_* + e' H e / 2 + dither_penalty(H)``, updated each
iteration (the only nonlinearity); :meth:`~AveragedMap.matrices` uses it at ``e = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np

from ...errors import DesignError
from .mes import curvature_of, decay_of, dither_factor

__all__ = ["AveragedMap", "averaged_map", "gain_warnings", "washout_gain"]

_TWO_PI = 2.0 * math.pi
#: Iterations :meth:`AveragedMap.halving_iteration` looks ahead.
HALVING_HORIZON = 10000
#: Iterations over which the second-order mean is taken.
SECOND_ORDER_SAMPLES = 8192


def _sig(v: float) -> str:
    """Three significant digits (deterministic text)."""
    return f"{v:.3g}"


@dataclass(frozen=True)
class AveragedMap:
    """The averaged map of one MES estimator: "mean step of parameter ``i`` per iteration ``= -c_i dJ/dDelta_i``".

    Built by :func:`averaged_map`; the derivations are in the module docstring.

    Attributes
    ----------
    variant, equation : str
        As :class:`~esiac_sym.synthesis.estimator.mes.MESModel`.
    gain : tuple of float
        ``c_i`` at ``Jbar = 0`` (Newton: ``gamma Re G_h(theta_i) / Re G_h(2 theta_i)``, exact for a diagonal ``H``).
    sign_factor : tuple of (str, float)
        The factor of ``c_i`` that sets its sign, e.g. ``("cos(omega_1 t_f)", -0.2426)``.
    climbs : tuple of int
        0-based parameters with ``c_i <= 0`` (averaged update climbs the cost).
    dither_amplitude : tuple of float
        Amplitude of the dither in ``D^_i``.
    j_excursion : tuple of float
        Amplitude per unit of ``J`` of the J-proportional oscillation of the estimate (0: none).
    derivation : str
        One paragraph for the report.
    gain_per_j : tuple of float
        ``c1_i``: ``c_i(Jbar) = gain_i + gain_per_j_i Jbar`` (0 for the filtered variants).
    start_offset, start_offset_per_j : tuple of float
        Mean estimate at ``k = 0`` minus the estimate itself: ``start_offset + start_offset_per_j J(0)``.
    lowpass : float
        ``l`` (1: no low-pass state).
    theta : tuple of float
        ``omega_i t_f mod 2 pi``.
    """

    variant: str
    equation: str
    gain: Tuple[float, ...]
    sign_factor: Tuple[Tuple[str, float], ...]
    climbs: Tuple[int, ...]
    dither_amplitude: Tuple[float, ...]
    j_excursion: Tuple[float, ...]
    derivation: str
    gain_per_j: Tuple[float, ...] = ()
    start_offset: Tuple[float, ...] = ()
    start_offset_per_j: Tuple[float, ...] = ()
    lowpass: float = 1.0
    theta: Tuple[float, ...] = ()
    #: Filtered/Newton: integrator gains (``gamma_i``; Newton: one entry) and demodulation gains (``g_i`` or
    #: ``Re G_h``).
    _integrator: Tuple[float, ...] = field(default=(), repr=False)
    _demod: Tuple[float, ...] = field(default=(), repr=False)
    #: Newton: ``F`` (row-major, n x n).
    _hessian_factor: Tuple[float, ...] = field(default=(), repr=False)
    _h: float = field(default=0.0, repr=False)
    #: the filtered ES's Polyak step: its eps (0: the gradient step); a decaying dither's (rho, floor) or ()
    _normalized: float = field(default=0.0, repr=False)
    _decay: Tuple[float, ...] = field(default=(), repr=False)
    #: the filtered ES's Newton step with the model's curvature (FilteredMES(curvature=...)): gamma is then a rate
    _scheduled: bool = field(default=False, repr=False)
    #: Plain variants: the phasors ``P0_i`` (dither of the estimate) and ``Q_i`` (update per unit of ``J``).
    _dither_phasor: Tuple[complex, ...] = field(default=(), repr=False)
    _demod_phasor: Tuple[complex, ...] = field(default=(), repr=False)
    #: Gain-sign explanation and remedy, for :func:`gain_warnings`.
    _why: str = field(default="", repr=False)
    _remedy: str = field(default="", repr=False)
    _sign_args: Tuple[str, ...] = field(default=(), repr=False)

    @property
    def n_params(self) -> int:
        return len(self.gain)

    @property
    def structure(self) -> str:
        """``"plain"``, ``"filtered"`` or ``"newton"``: the shape of :meth:`matrices`."""
        return {"filtered_es": "filtered", "newton_es": "newton"}.get(self.variant, "plain")

    # -- the linear recursion ------------------------------------------------------------------------------
    def _H(self, H) -> np.ndarray:
        Hm = np.atleast_2d(np.asarray(H, dtype=float))
        n = self.n_params
        if Hm.shape != (n, n) or not np.all(np.isfinite(Hm)):
            raise DesignError(f"averaged map: the Hessian must be a finite {n} x {n} matrix, got shape {Hm.shape}")
        return 0.5 * (Hm + Hm.T)

    def _gain_matrices(self, H: np.ndarray, jbar: float, order: int = 1) -> Tuple[np.ndarray, np.ndarray]:
        """(K, D) with the linear mean step ``-K D H e`` (plain: ``(G H^-1 or C, I)``, see :meth:`effective_gain`)."""
        n = self.n_params
        if self.structure == "plain":
            return self._plain_gain(H, jbar, order), np.eye(n)
        if self.structure == "filtered":
            if self._scheduled:  # the step divides by the model's curvature: at the minimizer, H's own diagonal
                return np.diag(np.asarray(self._integrator) / (np.asarray(self._demod) * np.diag(H))), \
                    np.diag(self._demod)
            return np.diag(self._integrator), np.diag(self._demod)
        FH = np.asarray(self._hessian_factor).reshape(n, n) * H
        try:
            Gam = np.linalg.inv(FH)
        except np.linalg.LinAlgError:
            raise DesignError("newton_es averaged map: the Hessian with its washout factors (F .* H) is singular; "
                              "the Riccati filter has no equilibrium") from None
        return self._integrator[0] * Gam, np.diag(self._demod)

    def _plain_gain(self, H: np.ndarray, jbar: float, order: int) -> np.ndarray:
        """``C`` with the linear mean step ``-C H e``: first order ``diag(c0 + c1 jbar)``; second order adds ``-M H^+``.

        Second order (plain variants): ``M`` is the mean of ``f_e(k) w(k)`` (module docstring), computed on
        :data:`SECOND_ORDER_SAMPLES` iterations; it holds ``c1 jbar`` and the cross terms between parameters.
        The returned ``C`` satisfies ``C H = diag(c0) H - M`` (``C = (diag(c0) H - M) H^-1``).
        """
        c0 = np.asarray(self.gain)
        if order == 1:
            return np.diag(c0 + np.asarray(self.gain_per_j) * jbar)
        if order != 2:
            raise DesignError(f"averaged map: order must be 1 or 2, got {order!r}")
        G = np.diag(c0) @ H - self._second_order(H, jbar - self.dither_penalty(H))
        return G @ np.linalg.pinv(H)

    def _second_order(self, H: np.ndarray, j_star: float) -> np.ndarray:
        """``M``: the second-order mean step ``+M e`` of ``e(k+1) = e(k) + q(k) J(k)``,
        ``J = j_star + (e+u)'H(e+u)/2``."""
        k = np.arange(SECOND_ORDER_SAMPLES)[:, None]
        ph = np.exp(1j * np.asarray(self.theta)[None, :] * k)
        q = np.real(np.asarray(self._demod_phasor)[None, :] * ph)   # (N, n) demodulation per unit J
        u = np.real(np.asarray(self._dither_phasor)[None, :] * ph)  # (N, n) dither of the estimate
        Hu = u @ H
        A = j_star + 0.5 * np.sum(u * Hu, axis=1)
        W0 = _antiderivative(q * A[:, None])                                 # (N, n)
        W1 = _antiderivative(q[:, :, None] * Hu[:, None, :])                 # (N, n, n)
        term1 = np.einsum("ki,kl,klj->ij", q, Hu, W1) / k.size
        term2 = np.einsum("ki,kj->ij", q, W0 @ H) / k.size
        return term1 + term2

    def effective_gain(self, H, j_star: float = 0.0, order: int = 2) -> np.ndarray:
        """The matrix ``G`` of the linear averaged step ``e(k+1) - e(k) = -G e(k)`` at the low-pass steady state.

        ``diag(c) H`` to first order (``c = c0 + c1 (j_star + dither_penalty(H))``); ``order=2`` (plain variants,
        the default) adds the second-order mean (module docstring). Filtered: ``diag(gamma_i g_i) H``; Newton:
        ``gamma (F .* H)^-1 diag(Re G_h) H``.
        """
        Hm = self._H(H)
        K, D = self._gain_matrices(Hm, float(j_star) + self.dither_penalty(Hm), order)
        return K @ D @ Hm

    def _phi(self, H: np.ndarray, jbar: float, order: int = 1) -> Tuple[np.ndarray, np.ndarray]:
        n = self.n_params
        K, D = self._gain_matrices(H, jbar, order)
        if self.structure == "plain":
            return np.eye(n) - K @ H, np.eye(n)
        lp = self.lowpass
        top = np.hstack([np.eye(n) - lp * K @ D @ H, -(1.0 - lp) * K])
        bottom = np.hstack([lp * D @ H, (1.0 - lp) * np.eye(n)])
        return np.vstack([top, bottom]), np.hstack([np.eye(n), np.zeros((n, n))])

    def matrices(self, H, j_star: float = 0.0, order: int = 2) -> Tuple[np.ndarray, np.ndarray]:
        """``(Phi, E)`` of the averaged linear recursion ``s(k+1) = Phi s(k)``, ``e = E s``, around the minimizer.

        Parameters
        ----------
        H : (n, n) array
            Hessian of the cost with respect to ``Delta_hat`` at the minimizer.
        j_star : float
            Cost at the minimizer (enters the paper's forms through ``Jbar = j_star + dither_penalty(H)``).
        order : {1, 2}
            Averaging order of the plain variants (2: with the second-order mean, see the module docstring;
            the filtered variants are first order either way).
        """
        Hm = self._H(H)
        return self._phi(Hm, float(j_star) + self.dither_penalty(Hm), order)

    def rate(self, H, j_star: float = 0.0, order: int = 2) -> float:
        """Spectral radius of ``Phi`` (< 1: the averaged estimate converges; the error shrinks by it per iteration)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrices(H, j_star, order)[0]))))

    def step_bound(self, H, j_star: float = 0.0, order: int = 2) -> float:
        """``max mu l / (2 - l)`` over the eigenvalues ``mu`` of :meth:`effective_gain`: stable iff < 2 (and every
        ``mu > 0``, see :attr:`climbs`); ``max mu`` for the plain variants (``l = 1``)."""
        mu = float(np.max(np.real(np.linalg.eigvals(self.effective_gain(H, j_star, order)))))
        lp = self.lowpass
        return mu * lp / (2.0 - lp)

    def instant_gain(self, H, e) -> float:
        """Size of the unaveraged loop at error ``e``: the largest per-iteration change of the estimate per unit of
        its own error, ``max_k |d step(k) / d e|`` (rank one: ``|q| |H e|``, ``q`` the update per unit of ``J``).

        Plain variants ``|Q|``; filtered ``|gamma| max|G_h|`` (``max|G_h| = 2 / (2 - h)``, at ``theta = pi``);
        Newton ``gamma |Gam M|`` with ``Gam = (F .* H)^-1``, ``M_i = 2 / a_i``. The averaged map holds while this
        is small (the estimate moves little within a dither period); it is a conservative measure, not a sharp
        threshold. :meth:`step_bound` < 2 is necessary, not sufficient: measured on ``J = e' diag(1.5, 0.4) e / 2``,
        the filtered ES with ``h = 0.5``, ``|e0| = 7 a`` converged at step_bound 0.2 (instant_gain 8.8) and
        diverged at step_bound 0.35 (instant_gain 15).
        """
        Hm = self._H(H)
        g = float(np.linalg.norm(Hm @ np.asarray(e, dtype=float).ravel()))
        if self.structure == "plain":
            return float(np.linalg.norm(np.abs(np.asarray(self._demod_phasor)))) * g
        washout = 2.0 / (2.0 - self._h)
        if self.structure == "filtered":
            return float(np.linalg.norm(self._integrator)) * washout * g
        K, _ = self._gain_matrices(Hm, 0.0)
        return float(np.linalg.norm(K @ (2.0 / np.asarray(self.dither_amplitude)))) * washout * g

    def dither_penalty(self, H) -> float:
        """Mean extra cost of the dither, ``sum_i A_i^2 H_ii / 4`` (``A`` = :attr:`dither_amplitude`)."""
        Hm = self._H(H)
        return float(np.sum(np.square(self.dither_amplitude) * np.diag(Hm)) / 4.0)

    def predict(self, H, e0, iterations: int, j_star: float = 0.0, order: int = 2,
                stop_at: Optional[float] = None) -> np.ndarray:
        """``|e_k|`` (Euclidean), ``k = 0..iterations``, of the averaged estimate on ``J = e' H e / 2 + j_star``.

        ``e_0 = |e0|``, the estimate's own error; from it the mean starts at ``e0 + start_offset +
        start_offset_per_j J(0)`` (the J-proportional sums of the paper's forms, module docstring), with the
        low-pass state at zero. The linear map is :meth:`matrices`; the paper's forms add ``-diag(c1) (e' H e / 2)
        H e`` (their gain grows with ``J``), updated each iteration. The estimate is the parameter state without
        dither for eqs. ``esa``, ``mes`` and the filtered variants (``x``, ``th``), and ``D^`` itself for the
        ``esa_gen`` forms. ``stop_at``: return the sequence up to the first ``|e_k| <= stop_at`` (shorter).
        A state that no longer changes (to 1e-15 relative) keeps its value to the end.
        """
        Hm = self._H(H)
        e0 = np.asarray(e0, dtype=float).ravel()
        n = self.n_params
        if e0.size != n:
            raise DesignError(f"averaged map: e0 has {e0.size} entries but the MES has {n} parameters")
        if self._normalized > 0:
            return self._predict_polyak(Hm, e0, int(iterations), float(j_star), stop_at)
        pen = self.dither_penalty(Hm)
        j0 = float(j_star) + 0.5 * float(e0 @ Hm @ e0)
        e = e0 + np.asarray(self.start_offset) + np.asarray(self.start_offset_per_j) * (j0 + pen)
        s = np.concatenate([e, np.zeros(0 if self.structure == "plain" else n)])
        out = np.empty(int(iterations) + 1)
        out[0] = float(np.linalg.norm(e0))
        Phi = self.matrices(Hm, j_star, order)[0]
        c1H = np.asarray(self.gain_per_j)[:, None] * Hm if self.structure == "plain" else None
        for k in range(1, int(iterations) + 1):
            e = s[:n]
            nxt = Phi @ s
            if c1H is not None:
                nxt -= 0.5 * float(e @ Hm @ e) * (c1H @ e)
            still = bool(np.all(np.abs(nxt - s) <= 1e-15 * np.abs(s)))
            s = nxt
            out[k] = float(np.linalg.norm(s[:n]))
            if not math.isfinite(out[k]) or out[k] > 1e150:
                out[k:] = math.inf
                break
            if stop_at is not None and out[k] <= stop_at:
                return out[:k + 1]
            if still:  # a fixed point of the map (no gain, or converged to the last bit)
                out[k:] = out[k]
                break
        return out

    def _predict_polyak(self, H: np.ndarray, e0: np.ndarray, iterations: int, j_star: float,
                        stop_at: Optional[float]) -> np.ndarray:
        """The filtered ES with Polyak's step, averaged (nonlinear, see the module docstring): ``xi(k+1) = xi(k) +
        l (D H e(k) - xi(k))``, ``e(k+1) = e(k) - gamma Jbar(k) g / (|g|^2 + eps^2)``, ``g = 2 xi(k+1) / a``,
        ``Jbar(k) = j_star + c_k^2 dither_penalty + e(k)' H e(k) / 2`` (``c_k`` the decaying dither's factor)."""
        n = self.n_params
        D = np.asarray(self._demod, dtype=float)
        a = np.asarray(self.dither_amplitude, dtype=float)
        gam = np.asarray(self._integrator, dtype=float)
        eps2 = self._normalized ** 2
        pen = self.dither_penalty(H)
        lp = self.lowpass
        e, xi = e0.copy(), np.zeros(n)
        out = np.empty(iterations + 1)
        out[0] = float(np.linalg.norm(e0))
        for k in range(iterations):
            c = dither_factor(k, self._decay or None)
            jbar = j_star + c * c * pen + 0.5 * float(e @ H @ e)
            xi = xi + lp * (D * (H @ e) - xi)
            g = 2 * xi / a
            e = e - gam * jbar * g / (float(g @ g) + eps2)
            out[k + 1] = float(np.linalg.norm(e))
            if not math.isfinite(out[k + 1]) or out[k + 1] > 1e150:
                out[k + 1:] = math.inf
                break
            if stop_at is not None and out[k + 1] <= stop_at:
                return out[:k + 2]
        return out

    def halving_iteration(self, H, e0, j_star: float = 0.0, order: int = 2) -> Optional[float]:
        """First ``k`` (linear interpolation between iterations) with ``|e_k| <= |e0| / 2``; None if not within
        10000."""
        e0 = np.asarray(e0, dtype=float).ravel()
        errs = self.predict(H, e0, HALVING_HORIZON, j_star, order, stop_at=0.5 * float(np.linalg.norm(e0)))
        return _halving(errs)

    def to_dict(self) -> dict:
        return {
            "variant": self.variant,
            "equation": self.equation,
            "statement": "mean step of parameter i per iteration = -c_i dJ/dDelta_i, c_i = gain_i + gain_per_j_i Jbar",
            "gain": list(self.gain),
            "gain_per_j": list(self.gain_per_j),
            "sign_factor": [{"factor": s, "value": v} for s, v in self.sign_factor],
            "climbs": list(self.climbs),
            "dither_amplitude": list(self.dither_amplitude),
            "j_excursion": list(self.j_excursion),
            "start_offset": list(self.start_offset),
            "start_offset_per_j": list(self.start_offset_per_j),
            "lowpass": self.lowpass,
            "theta": list(self.theta),
            "derivation": self.derivation,
        }


def _halving(errs: Sequence[float]) -> Optional[float]:
    """First ``k`` with ``errs[k] <= errs[0] / 2``, linearly interpolated between iterations; None if never."""
    errs = np.asarray(errs, dtype=float)
    target = 0.5 * errs[0]
    hit = np.flatnonzero(errs <= target)
    if hit.size == 0:
        return None
    k = int(hit[0])
    if k == 0:
        return 0.0
    before, after = errs[k - 1], errs[k]
    return float(k - 1 + (before - target) / (before - after))


def _antiderivative(F: np.ndarray) -> np.ndarray:
    """``W(k) = sum_{m<k} F(m)`` of the zero-mean part of ``F`` (axis 0), shifted to zero mean."""
    F = F - F.mean(axis=0)
    W = np.concatenate([np.zeros_like(F[:1]), np.cumsum(F, axis=0)[:-1]])
    return W - W.mean(axis=0)


def washout_gain(theta, h: float) -> np.ndarray:
    """``Re G_h(e^{j theta})``, ``G_h(z) = (z - 1) / (z - 1 + h)``."""
    z = np.exp(1j * np.asarray(theta, dtype=float))
    return np.real((z - 1.0) / (z - 1.0 + h))


def averaged_map(mes, t_f: Optional[float] = None) -> AveragedMap:
    """The averaged map of a built MES (any variant); derivations in the module docstring.

    Parameters
    ----------
    mes : MESModel
    t_f : float, optional
        Cycle time, for a continuous MES built without one (the design's ``t_f``).

    Raises
    ------
    DesignError
        No cycle time, or an unknown variant.
    """
    tf = mes.t_f if mes.t_f is not None else t_f
    if tf is None or not tf > 0:
        raise DesignError(f"averaged map of MES {mes.variant}: needs the cycle time t_f > 0, got {tf!r}")
    tf = float(tf)
    v = mes.variant
    w = np.asarray(mes.param("omega"), dtype=float)
    n = w.size
    th_raw = w * tf
    th = np.mod(th_raw, _TWO_PI)
    s2 = np.sin(th / 2.0)  # > 0 for th in (0, 2 pi)
    zeros = (0.0,) * n
    extra = {}
    if v == "esa":
        a = np.asarray(mes.param("a"))
        P0 = -a * np.exp(-1j * th)
        Q = a * tf + 0j
        c0 = a ** 2 * tf * np.cos(th) / 2.0
        c1 = a ** 2 * tf ** 2 / 4.0
        exc = a * tf / (2.0 * s2)
        off, off_j = np.zeros(n), a * tf / 2.0
        factor, fname, fargs = np.cos(th_raw), "cos(omega_{i} t_f)", "cos({x})"
        why = "eq. esa demodulates J(k) one step after the dither that produced it"
        remedy = "choose omega_{i} with cos(omega_{i} t_f) > 0"
        text = ("eq. esa demodulates J(k) with cos(w t_f k) one step after the dither -a cos(w t_f (k-1)) that "
                "produced it: averaged, x_i moves by -(a_i^2 t_f cos(w_i t_f) / 2) dJ/dDelta_i per iteration, plus "
                "-(a_i^2 t_f^2 Jbar / 4) dJ/dDelta_i from the J-proportional oscillation (amplitude "
                "a_i t_f Jbar / (2 |sin(w_i t_f / 2)|)) of x; it descends only where cos(w_i t_f) > 0.")
    elif v == "esa_gen_discrete":
        al, ka = np.asarray(mes.param("alpha")), np.asarray(mes.param("kappa"))
        A = tf * al * np.sqrt(w) / (2.0 * s2)
        P0 = -1j * A * np.exp(-0.5j * th)
        Q = 1j * tf * ka * np.sqrt(w)
        c0 = tf ** 2 * al * ka * w / np.tan(th / 2.0) / 4.0
        c1 = tf ** 2 * ka ** 2 * w / 4.0
        exc = tf * ka * np.sqrt(w) / (2.0 * s2)
        off = tf * al * np.sqrt(w) / 2.0
        off_j = -tf * ka * np.sqrt(w) / np.tan(th / 2.0) / 2.0
        factor, fname, fargs = 1.0 / np.tan(th_raw / 2.0), "cot(omega_{i} t_f / 2)", "cot({x} / 2)"
        why = ("the discrete eq. esa_gen's dither is the running sum of cos(omega t_f k), which the demodulating "
               "sin(omega t_f k) sees half a step late")
        remedy = "choose omega_{i} with omega_{i} t_f mod 2 pi in (0, pi)"
        text = ("the discrete eq. esa_gen sums its dither: D^ oscillates with amplitude t_f alpha_i sqrt(w_i) / "
                "(2 sin(theta_i / 2)) and is demodulated by sin(theta_i k), half a step off: averaged, D^_i moves by "
                "-(t_f^2 alpha_i kappa_i w_i cot(theta_i / 2) / 4) dJ/dDelta_i, plus -(t_f^2 kappa_i^2 w_i Jbar / 4) "
                "dJ/dDelta_i from the J-proportional oscillation (amplitude t_f kappa_i sqrt(w_i) Jbar / "
                "(2 sin(theta_i / 2))): the step is proportional to J itself, so far from the optimum the excursion "
                "dominates and "
                "near it a cost J_* > 0 leaves that oscillation; theta_i = w_i t_f mod 2 pi must lie in (0, pi).")
    elif v == "mes":
        a = np.asarray(mes.param("a"))
        P0 = -a + 0j
        Q = -1j * (a / w) * (np.exp(1j * th) - 1.0)
        c0 = a ** 2 * np.sin(th) / (2.0 * w)
        c1 = a ** 2 * (1.0 - np.cos(th)) / (2.0 * w ** 2)
        exc = a / w
        off, off_j = np.zeros(n), np.zeros(n)
        factor, fname, fargs = np.sin(th_raw), "sin(omega_{i} t_f)", "sin({x})"
        why = ("sampled once per cycle, eq. mes integrates the demodulation of J(k) over the cycle after the one "
               "that produced it")
        remedy = "choose omega_{i} with sin(omega_{i} t_f) > 0"
        text = ("eq. mes run with J(k) held over the next cycle integrates its demodulation to (a/w)(sin(theta (k+1)) "
                "- sin(theta k)): averaged, x_i moves by -(a_i^2 sin(w_i t_f) / (2 w_i)) dJ/dDelta_i per iteration, "
                "plus -(a_i^2 (1 - cos(w_i t_f)) Jbar / (2 w_i^2)) dJ/dDelta_i from the J-proportional oscillation "
                "(a_i / w_i) Jbar sin(theta k); it descends only where sin(w_i t_f) > 0.")
    elif v == "esa_gen":
        a, kk = np.asarray(mes.param("a")), np.asarray(mes.param("k"))
        P0 = -1j * a / np.sqrt(w)
        Q = (kk / np.sqrt(w)) * (np.exp(1j * th) - 1.0)
        c0 = kk * a * np.sin(th) / (2.0 * w)
        c1 = kk ** 2 * (1.0 - np.cos(th)) / (2.0 * w)
        exc = kk / np.sqrt(w)
        off, off_j = np.zeros(n), -kk / np.sqrt(w)
        factor, fname, fargs = np.sin(th_raw), "sin(omega_{i} t_f)", "sin({x})"
        why = ("sampled once per cycle, eq. esa_gen integrates the demodulation of J(k) over the cycle after the one "
               "that produced it")
        remedy = "choose omega_{i} with sin(omega_{i} t_f) > 0"
        text = ("eq. esa_gen run with J(k) held over the next cycle: D^_i carries the dither (a_i / sqrt(w_i)) "
                "sin(theta k) and the demodulation integrates to (k_i / sqrt(w_i))(cos(theta (k+1)) - cos(theta k)): "
                "averaged, D^_i moves by -(k_i a_i sin(w_i t_f) / (2 w_i)) dJ/dDelta_i, plus -(k_i^2 (1 - cos(w_i "
                "t_f)) Jbar / (2 w_i)) dJ/dDelta_i from the J-proportional oscillation (k_i / sqrt(w_i)) Jbar "
                "cos(theta k); it descends only where sin(w_i t_f) > 0.")
    elif v in ("filtered_es", "newton_es"):
        a = np.asarray(mes.param("a"))
        h, lp = float(mes.param("h")[0]), float(mes.param("l")[0])
        R = washout_gain(th, h)
        P0 = -1j * a
        exc, off, off_j, c1 = zeros, np.zeros(n), np.zeros(n), np.zeros(n)
        why = "the washout's Re G_h(omega t_f) vanishes"
        remedy = "choose omega_{i} with omega_{i} t_f away from multiples of 2 pi"
        extra.update(lowpass=lp, _h=h)
        if v == "filtered_es":
            gam = np.asarray(mes.param("gamma"), dtype=float) * np.ones(n)
            g = a * R / 2.0
            c0 = gam * g
            factor, fname, fargs = R, "Re G_h(omega_{i} t_f)", "Re G_h({x})"
            extra.update(_integrator=tuple(float(x) for x in gam), _demod=tuple(float(x) for x in g))
            text = ("the washout G_h(z) = (z - 1)/(z - 1 + h) passes the dither's response with Re G_h(theta_i) = "
                    "(1 - h/2)|e^{j theta_i} - 1|^2 / |e^{j theta_i} - 1 + h|^2 > 0 and removes the mean of J; "
                    "eta sin(theta_i k) demodulates the dither that produced J(k): averaged, the low-pass state tracks "
                    "(a_i Re G_h(theta_i) / 2) dJ/dDelta_i and th_i moves by -gamma_i times it: c_i = gamma_i a_i "
                    "Re G_h(theta_i) / 2, positive for any 0 < h < 2.")
            rec = dict(mes.params)
            if rec.get("normalized") is not None:
                eps = float(rec["normalized"][0])
                extra.update(_normalized=eps)
                text += (" Normalized (Polyak) step: g = 2 xi / a tracks Re G_h(theta) dJ/dDelta and the washout's "
                         "J_f the mean Jbar, so th moves by -gamma Jbar g / (|g|^2 + eps^2); on J = J_* + e' H e / 2 "
                         "this is nonlinear in e (the prediction iterates it): far from the minimum, where eps << |g| "
                         "and J_* is small, about -gamma e / (2 Re G_h) per iteration whatever the curvature; near it "
                         "a gradient step of gain gamma Jbar / eps^2. The gains c above are those of the gradient "
                         "step it normalizes.")
            table = curvature_of(rec, n)
            if table is not None:
                extra.update(_scheduled=True)
                pts, vals = table
                th0 = np.asarray(mes.initial_state[:n], dtype=float)
                H0 = np.array([np.interp(th0[i], pts[i], vals[i]) for i in range(n)])
                c0 = gam / H0
                text += (" Newton step with the model's curvature: th_i moves by -gamma_i 2 xi_i / (a_i "
                         "Re G_h(theta_i) H_i(th_i)), H_i the curvature table at the centre, so c_i = gamma_i / "
                         "H_i(th_i) (above: at the start) and the averaged error contracts by 1 - gamma_i per "
                         "iteration wherever the table is the cost's curvature (the prediction takes it at the "
                         "minimizer, H's diagonal).")
            if decay_of(rec) is not None:
                extra.update(_decay=decay_of(rec))
                text += (" Decaying dither: the demodulation divides by the amplitude's factor c_k, so the gains do "
                         "not decay; the dither's penalty does, as c_k^2.")
        else:
            gam = float(mes.param("gamma")[0])
            F = np.empty((n, n))
            for i in range(n):
                for j in range(n):
                    F[i, j] = washout_gain(2 * th[i], h) if i == j else \
                        0.5 * (washout_gain(th[i] - th[j], h) + washout_gain(th[i] + th[j], h))
            F2 = np.diag(F)
            c0 = gam * R / F2
            factor = R / F2
            fname, fargs = "Re G_h(omega_{i} t_f) / Re G_h(2 omega_{i} t_f)", "Re G_h({x}) / Re G_h(2 {x})"
            extra.update(_integrator=(gam,), _demod=tuple(float(x) for x in R),
                         _hessian_factor=tuple(float(x) for x in F.ravel()))
            text = ("g tracks Re G_h(theta_i) dJ/dDelta_i and Hh tracks F .* H (F_ii = Re G_h(2 theta_i), F_ij = "
                    "(Re G_h(theta_i - theta_j) + Re G_h(theta_i + theta_j)) / 2: the washout at the frequencies the "
                    "Hessian terms of J oscillate at); with the Riccati filter at its equilibrium Gam = (F .* H)^-1 "
                    "the averaged step is -gamma (F .* H)^-1 diag(Re G_h(theta)) H e: about gamma e whatever the "
                    "curvature (gamma Re G_h(theta_i) / Re G_h(2 theta_i) per parameter for a diagonal H).")
            rec = dict(mes.params)
            if rec.get("regularization") is not None:
                text += (" Regularized step: (sym(Hh) + eps I)^-1 in place of the Riccati filter, the same "
                         "equilibrium to O(eps / |H|); the trust box max_step, when set, bounds what the map "
                         "predicts far from the minimum.")
    else:
        raise DesignError(f"averaged map: unknown MES variant {v!r}")
    if v not in ("filtered_es", "newton_es"):
        extra.update(_dither_phasor=tuple(complex(p) for p in P0), _demod_phasor=tuple(complex(x) for x in Q))
    gain = tuple(float(x) for x in np.broadcast_to(c0, (n,)))
    return AveragedMap(
        variant=v,
        equation=mes.equation,
        gain=gain,
        sign_factor=tuple((fname.format(i=i + 1), float(f)) for i, f in enumerate(np.broadcast_to(factor, (n,)))),
        climbs=tuple(i for i, c in enumerate(gain) if not c > 0),
        dither_amplitude=tuple(float(abs(p)) for p in P0),
        j_excursion=tuple(float(x) for x in np.broadcast_to(exc, (n,))),
        derivation=text,
        gain_per_j=tuple(float(x) for x in np.broadcast_to(c1, (n,))),
        start_offset=tuple(float(x) for x in np.broadcast_to(off, (n,))),
        start_offset_per_j=tuple(float(x) for x in np.broadcast_to(off_j, (n,))),
        theta=tuple(float(x) for x in th),
        _why=why,
        _remedy=remedy,
        _sign_args=tuple(fargs.format(x=_sig(x)) for x in th_raw),
        **extra,
    )


def gain_warnings(mes, t_f: Optional[float] = None) -> Tuple[str, ...]:
    """One line per parameter whose averaged update climbs the cost, naming it and the value.

    e.g. ``"MES parameter 1 (delta_hat_1): averaged update climbs the cost: cos(omega_1 t_f) = cos(29.6) = -0.243
    (eq. esa demodulates J(k) one step after the dither that produced it); choose omega_1 with cos(omega_1 t_f) >
    0"``. Values with 3 significant digits.
    """
    m = mes if isinstance(mes, AveragedMap) else averaged_map(mes, t_f)
    out = []
    for i in m.climbs:
        name, value = m.sign_factor[i]
        sub = str(i + 1)
        out.append(f"MES parameter {sub} (delta_hat_{sub}): averaged update climbs the cost: {name} = "
                   f"{m._sign_args[i]} = {_sig(value)} ({m._why}); {m._remedy.format(i=sub)}")
    return tuple(out)
