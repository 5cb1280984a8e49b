"""Design stage, step 3b: the multiparametric extremum-seeking (MES) estimators.

Four variants of the paper and two beyond it, one spec class each; ``i`` runs
over the estimated parameters, ``k = 0, 1, ...`` over the cycles, ``J(k)`` is
the cost of cycle ``k``, run with ``D^(k)``:

* :class:`ContinuousMES` -- eq. ``mes``:
  ``x_i' = a_i sin(w_i t + pi/2) J``, ``D^_i = x_i + a_i sin(w_i t - pi/2)``;
* :class:`ContinuousMESGen` -- eq. ``esa_gen``:
  ``D^_i' = a_i sqrt(w_i) cos(w_i t) - k_i sqrt(w_i) sin(w_i t) J``;
* :class:`DiscreteMES` -- eq. ``esa`` of the state-dependent example (Sec. 5.2),
  the discrete version of eq. ``mes`` with step ``t_f``:
  ``x_i(k+1) = x_i(k) + a_i t_f sin(w_i t_f k + pi/2) J(k)``,
  ``D^_i(k+1) = x_i(k+1) + a_i sin(w_i t_f k - pi/2)``;
* :class:`DiscreteMESGen` -- the discrete eq. ``esa_gen`` of the time-varying example (Sec. 5.4):
  ``D^_i(k+1) = D^_i(k) + t_f (a_i sqrt(w_i) cos(w_i t_f k) - k_i sqrt(w_i) sin(w_i t_f k) J(k))``;
* :class:`FilteredMES` -- *not in the paper*: classical discrete ES with a
  washout (high-pass) filter on ``J`` and a low-pass filter on the demodulated
  gradient (Krstic and Wang 2000, Automatica 36(4); Ariyur and Krstic 2003,
  *Real-Time Optimization by Extremum-Seeking Control*, Wiley). With
  ``theta_i = w_i t_f`` and the state ``[th (n), xi (n), jf (1)]``::

      jk  = J(k) if k = 0 else jf(k)      (the washout starts at the first cost)
      eta = J(k) - jk                     (high-passed cost)
      jf(k+1) = jk + h eta
      xi(k+1) = xi(k) + l (eta sin(theta k) - xi(k))
      th(k+1) = P(th(k) - gamma .* xi(k+1))
      D^(k+1) = P(th(k+1) + a .* sin(theta (k+1)))

  ``sin(theta k)`` is the dither that produced ``J(k)``: no lag between the
  dither and the demodulation. ``0 < h < 2`` (washout), ``0 < l <= 1``
  (``l = 1``: no low-pass);
* :class:`NewtonMES` -- *not in the paper*: Newton-based ES with a Hessian
  estimate and a Riccati filter for its inverse (Ghaffari, Krstic and Nesic
  2012, "Multivariable Newton-based extremum seeking", Automatica 48(8)),
  discrete form. State ``[th (n), g (n), Hh (n n), Gam (n n), jf (1)]``, the
  matrices column-major; ``jk``, ``eta``, ``jf`` as :class:`FilteredMES`,
  ``s_i = sin(theta_i k)``, ``M_i = (2 / a_i) s_i``,
  ``N_ii = (16 / a_i^2) (s_i^2 - 1/2)``, ``N_ij = (4 / (a_i a_j)) s_i s_j`` (``i != j``)::

      g(k+1)   = g + l (M eta - g)                  (gradient estimate)
      Hh(k+1)  = Hh + l (N eta - Hh)                (Hessian estimate)
      Gam(k+1) = Gam + r (Gam - Gam Hh(k+1) Gam)    (Riccati filter: Gam -> inverse of Hh)
      th(k+1)  = P(th - gamma Gam(k+1) g(k+1))
      D^(k+1)  = P(th(k+1) + a .* sin(theta (k+1)))

  The step ``gamma`` (scalar, ``0 < gamma <= 1`` typical) sets the rate
  independently of the curvature. ``Hh`` starts at ``inv(Gamma0)``, ``Gam`` at
  ``Gamma0`` (identity by default), ``0 < r < 1``.

Beyond the literature, compile-time options of the filtered and Newton ES
(the runtime's constants stay those above): a **decaying dither**
(``decay``, ``decay_floor``: cycle ``k`` dithers with ``a c_k``, ``c_k = f +
(1 - f) decay^k``, and the demodulation divides by ``c_k``); the filtered
ES's **normalized (Polyak) step** (``normalized``); the Newton ES's
**regularized step** ``(sym(Hh) + eps I)^-1 g`` with a gradient fallback
where it would climb (``regularization``); the filtered ES's **Newton step
with the model's curvature** (``curvature``: a table of ``d^2 J / d Delta^2``
against the estimate); and for both a **trust box** on the step that
shrinks with the dither (``max_step``). :func:`estimate_centre` gives ``th(k)``, the estimate
without its dither, from the estimates.

The paper starts ``x_i`` and ``D^_i`` at zero ("zero initial conditions"); both
are parameters (``x0``, ``delta0``). With ``x0 = 0`` the continuous eq. ``mes``
gives ``D^(0) = -a``, whereas Sec. 5.2 says ``D^`` starts at zero: the discrete
variants use ``delta0`` (default 0) for the first cycle.

Box bounds (every variant, ``bounds=(lo, hi)``, default none): ``P(v) =
min(max(v, lo), hi)`` componentwise. A discrete variant projects its
estimator's centre (``x`` of eq. ``esa``, ``D^`` of ``esa_gen``, ``th``) after
each update and the estimate it outputs; a continuous law uses the projection
operator on its centre (``x``, ``D^`` or ``th``): entry ``i`` of the
derivative is 0 where the centre is at or beyond ``hi_i`` and the derivative
is positive, or at or below ``lo_i`` and it is negative; its output is
``P(...)``. Initial centres and estimates are projected. Without bounds the
expressions are exactly those above.

Every spec also gives the continuous law (``rhs``, ``output``): the law itself,
or for a discrete variant the continuous law it discretizes -- eq. ``mes`` for
eq. ``esa``, eq. ``esa_gen`` with ``a = alpha``, ``k = kappa`` for the discrete
``esa_gen``, and for the filtered and Newton ES their continuous counterparts,
with every rate divided by ``t_f`` and ``sin(w t)`` for ``sin(theta k)``:
``jf' = (h / t_f)(J - jf)``, ``xi' = (l / t_f)((J - jf) sin(w t) - xi)``,
``th' = -(gamma / t_f) xi`` (filtered); ``g' = (l / t_f)(M(t)(J - jf) - g)``,
``Hh' = (l / t_f)(N(t)(J - jf) - Hh)``, ``Gam' = (r / t_f)(Gam - Gam Hh Gam)``,
``th' = -(gamma / t_f) Gam g`` (Newton); output ``P(th + a sin(w t))``. The
continuous washout starts at ``jf = 0`` (no first-cost start).

Checked when a spec is built: every vector a non-empty list of finite real
numbers, all of one length, ``t_f`` a finite number, the filters' constants in
range, ``Gamma0`` symmetric positive definite, ``lo_i < hi_i``. Checked by
:func:`build_mes` (errors otherwise): one entry per estimated parameter;
positive amplitudes, gains and ``t_f``;
the frequency conditions of the lemmas, ``w_i != w_j`` and ``w_i + w_j != w_k``
(``i = j`` included: ``2 w_i != w_k``, which the Hessian demodulation of the
Newton ES needs too); and, for the discrete variants, the same conditions on
the *sampled* frequencies ``w_i t_f mod 2 pi`` folded into ``[0, pi]`` (two
different ``w`` that alias to one sampled frequency cannot be told apart by
the demodulation), which must also not be 0 (a constant dither). Disable the
aliasing check with ``check_aliasing=False``.

:func:`default_frequencies` gives, for any number of parameters and any
``t_f``, frequencies that meet every one of these conditions (the proof is in
its docstring); the design uses them when the model file gives no MES.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple, Union

import casadi as ca
import numpy as np

from ...errors import DesignError
from ...model.expressions import check_numbers
from .frequencies import check_frequencies, default_frequencies

__all__ = ["ContinuousMES", "ContinuousMESGen", "DiscreteMES", "DiscreteMESGen", "FilteredMES", "NewtonMES",
           "MESSpec", "MESModel", "ParametricStep", "PARAMETRIC_LAYOUT", "build_mes", "parametric_step",
           "estimate_centre", "dither_factor", "decay_of", "curvature_of",
           "check_frequencies", "default_frequencies"]

Bounds = Optional[Tuple[Sequence[float], Sequence[float]]]


@dataclass(frozen=True)
class ContinuousMES:
    """Eq. ``mes``: dither amplitudes ``a``, frequencies ``omega`` [rad/s]; ``x0`` initial state (0).

    Parameters
    ----------
    a : sequence of float
        Dither amplitudes ``a_i``, one per parameter, positive.
    omega : sequence of float
        Dither frequencies ``w_i`` [rad/s], positive, meeting the lemma's conditions.
    x0 : sequence of float, optional
        Initial state ``x_i(0)`` (zeros); the first estimate is then ``x0 - a``.
    t_f : float, optional
        Cycle time, when this MES fixes it (else the design's ``t_f``).
    bounds : (sequence of float, sequence of float), optional
        Box ``(lo, hi)`` on the estimate, one entry per parameter each with
        ``lo_i < hi_i`` (see the module docstring); default none.

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, or violated frequency conditions.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.build_mes(es.ContinuousMES(a=[0.1], omega=[9.9]), 1).initial_delta_hat
    (-0.1,)
    """

    a: Sequence[float]
    omega: Sequence[float]
    x0: Optional[Sequence[float]] = None
    t_f: Optional[float] = None
    bounds: Bounds = None

    variant = "mes"
    equation = "eq. mes"
    kind = "continuous"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "omega"), ("x0",), t_f_required=False)


@dataclass(frozen=True)
class ContinuousMESGen:
    """Eq. ``esa_gen``: amplitudes ``a``, gains ``k``, frequencies ``omega``; ``delta0`` initial estimate (0).

    Parameters
    ----------
    a : sequence of float
        Dither amplitudes ``a_i``, one per parameter, positive.
    k : sequence of float
        Gains ``k_i`` on ``J``, positive.
    omega : sequence of float
        Dither frequencies ``w_i`` [rad/s], positive, meeting the lemma's conditions.
    delta0 : sequence of float, optional
        Initial estimate ``D^(0)`` (zeros).
    t_f : float, optional
        Cycle time, when this MES fixes it (else the design's ``t_f``).
    bounds : (sequence of float, sequence of float), optional
        Box ``(lo, hi)`` on the estimate, one entry per parameter each with
        ``lo_i < hi_i`` (see the module docstring); default none.

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, or violated frequency conditions.
    """

    a: Sequence[float]
    k: Sequence[float]
    omega: Sequence[float]
    delta0: Optional[Sequence[float]] = None
    t_f: Optional[float] = None
    bounds: Bounds = None

    variant = "esa_gen"
    equation = "eq. esa_gen"
    kind = "continuous"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "k", "omega"), ("delta0",), t_f_required=False)


@dataclass(frozen=True)
class DiscreteMES:
    """Eq. ``esa`` (Sec. 5.2, Table 2): amplitudes ``a``, frequencies ``omega``, cycle time ``t_f``.

    Parameters
    ----------
    a : sequence of float
        Dither amplitudes ``a_i``, one per parameter, positive.
    omega : sequence of float
        Dither frequencies ``w_i`` [rad/s], positive, meeting the lemma's conditions.
    t_f : float
        Cycle time, the step of the discretization.
    x0 : sequence of float, optional
        Initial state ``x_i(0)`` (zeros).
    delta0 : sequence of float, optional
        Estimate of the first cycle, ``D^(0)`` (zeros, as Sec. 5.2 says).
    check_aliasing : bool
        Check the frequency conditions on the sampled frequencies
        ``omega_i t_f mod 2 pi`` too (default True).
    bounds : (sequence of float, sequence of float), optional
        Box ``(lo, hi)`` on the estimate, one entry per parameter each with
        ``lo_i < hi_i`` (see the module docstring); default none.

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, or violated frequency conditions, the aliasing one
        included when checked.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.build_mes(es.DiscreteMES(a=[0.1], omega=[9.9], t_f=4.0), 1).equation
    'eq. esa (Sec. 5.2)'
    """

    a: Sequence[float]
    omega: Sequence[float]
    t_f: float
    x0: Optional[Sequence[float]] = None
    delta0: Optional[Sequence[float]] = None
    check_aliasing: bool = True
    bounds: Bounds = None

    variant = "esa"
    equation = "eq. esa (Sec. 5.2)"
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "omega"), ("x0", "delta0"), t_f_required=True)


@dataclass(frozen=True)
class DiscreteMESGen:
    """Discrete eq. ``esa_gen`` (Sec. 5.4, Table 3): ``alpha``, ``kappa``, ``omega``, ``t_f``.

    The default MES of :class:`esiac_sym.Design` (with Table 3's ``alpha = kappa = 0.01``).

    Parameters
    ----------
    alpha : sequence of float
        Dither amplitudes ``a_i`` of eq. ``esa_gen``, one per parameter, positive.
    kappa : sequence of float
        Gains ``k_i`` on ``J``, positive.
    omega : sequence of float
        Dither frequencies ``w_i`` [rad/s], positive, meeting the lemma's conditions.
    t_f : float
        Cycle time, the step of the discretization.
    delta0 : sequence of float, optional
        Estimate of the first cycle, ``D^(0)`` (zeros).
    check_aliasing : bool
        Check the frequency conditions on the sampled frequencies
        ``omega_i t_f mod 2 pi`` too (default True).
    bounds : (sequence of float, sequence of float), optional
        Box ``(lo, hi)`` on the estimate, one entry per parameter each with
        ``lo_i < hi_i`` (see the module docstring); default none.

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, or violated frequency conditions, the aliasing one
        included when checked.

    Examples
    --------
    >>> import esiac_sym as es
    >>> mes = es.build_mes(es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0), 1)
    >>> mes.variant, mes.kind, mes.initial_delta_hat
    ('esa_gen_discrete', 'discrete', (0.0,))
    >>> es.DiscreteMESGen(alpha=[0.05, 0.05], kappa=[0.05, 0.05], omega=[9.9, 9.9], t_f=4.0)
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: MES frequencies omega_1 = omega_2 = 9.9; the lemma needs omega_i != omega_j
    """

    alpha: Sequence[float]
    kappa: Sequence[float]
    omega: Sequence[float]
    t_f: float
    delta0: Optional[Sequence[float]] = None
    check_aliasing: bool = True
    bounds: Bounds = None

    variant = "esa_gen_discrete"
    equation = "discrete eq. esa_gen (Sec. 5.4)"
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("alpha", "kappa", "omega"), ("delta0",), t_f_required=True)


@dataclass(frozen=True)
class FilteredMES:
    """Discrete ES with washout and low-pass filters (Krstic and Wang 2000; Ariyur and Krstic 2003), not in the paper.

    Parameters
    ----------
    a, gamma, omega : sequence of float
        Dither amplitudes, integrator gains, frequencies [rad per time unit], one per parameter, all positive.
    t_f : float
        Cycle time; ``theta_i = omega_i t_f`` rad per cycle.
    h : float
        Washout (high-pass) constant, ``0 < h < 2``.
    l : float
        Low-pass constant of the demodulated gradient, ``0 < l <= 1`` (1: no low-pass).
    delta0 : sequence of float, optional
        Initial centre ``th`` and estimate (zeros).
    bounds : (lo, hi), optional
        Box on the estimate (see the module docstring).
    check_aliasing : bool
        Check the sampled frequency conditions.
    normalized : float, optional
        Beyond the filtered ES of the literature: Polyak's normalized step, with
        this regularization ``eps`` (> 0, in the unit of the gradient of J):
        ``th(k+1) = th(k) - gamma J_f g / (|g|^2 + eps^2)``, ``g = 2 xi / a`` the
        demodulated gradient estimate, ``J_f`` the filtered J. For a cost whose
        smallest value is 0 (a cycle on the reference with the uncertainty
        cancelled, as certainty equivalence gives at the true parameters) the
        step does not depend on the scale of J (with ``eps -> 0`` the iterates
        are the same for ``J`` and ``c J``), so one ``gamma`` (dimensionless)
        serves plants whose curvature differs across a prior range. Near the
        minimum the gradient estimate is mostly dither noise and the step can
        grow: ``eps`` bounds it (at most ``gamma J_f / (2 eps)``) at the price of
        that invariance. None (default): the gradient step ``th(k+1) = th(k) -
        gamma xi``. A compile-time choice: the runtime's constants stay ``a,
        gamma, omega, h, l``.
    decay, decay_floor : float
        Beyond the literature's filtered ES: a decaying dither. Cycle ``k``
        runs with the amplitudes ``a c_k``, ``c_k = f + (1 - f) decay^k``
        (``0 < decay <= 1``, 1 (default): constant; ``0 < f = decay_floor <=
        1``, default 0.1: the dither never vanishes, so the estimate keeps
        tracking a parameter that changes). The demodulation divides by ``c_k``
        (``xi`` stays an estimate of ``(a / 2) Re G_h dJ/dDelta`` at the
        initial amplitude), so the step's gain does not decay with the dither;
        only the dither's cost and its ripple in the estimate do. A
        compile-time choice, as ``normalized``.
    curvature : (points, values), optional
        Beyond the literature: a Newton step with the model's curvature. A
        table of the cost's curvature ``d^2 J / d Delta_i^2`` against the
        estimate ``Delta_i`` (at ``Delta^ = Delta``: what the cost's Hessian
        is on the plant whose parameter is ``Delta_i``), ``points`` and
        ``values`` each one list of ``L >= 1`` numbers per parameter (a flat
        list for one parameter), ``points`` increasing, ``values`` positive.
        The step is then ``th_i(k+1) = th_i(k) - gamma_i 2 xi_i / (a_i Re
        G_h(theta_i) H_i(th_i))``, ``H_i`` the table interpolated linearly
        (constant beyond its ends) at the centre: ``gamma_i`` is the averaged
        contraction per iteration on the plant the centre is at (``0 <
        gamma_i < 1`` typical), whatever the curvature, which on a payload's
        prior changes tenfold. :func:`esiac_sym.tune_over_prior` measures the
        table on its plants. Not with ``normalized``. A compile-time choice.
    max_step : sequence of float, optional
        Beyond the literature: a trust box on the step, one bound per
        parameter (> 0), that shrinks with the dither: the step ``th(k+1) -
        th(k)`` is scaled down, its direction kept, until no entry exceeds
        ``max_step_i c_(k+1)`` (the estimator moves no further than the
        region its dither explores; near a minimum, where the gradient
        estimate is mostly noise, a normalized step cannot jump). A
        compile-time choice, as ``normalized``.

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, ``h`` or ``l`` out of range, bad bounds, a ``normalized``
        that is not positive, or violated frequency conditions, the aliasing one
        included when checked.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.build_mes(es.FilteredMES(a=[0.1], gamma=[0.5], omega=[9.9], t_f=4.0), 1).state_layout
    '[theta (1), filtered gradient (1), filtered J (1)]'
    """

    a: Sequence[float]
    gamma: Sequence[float]
    omega: Sequence[float]
    t_f: float
    h: float = 0.5
    l: float = 1.0  # noqa: E741 (the filter's name in the literature)
    delta0: Optional[Sequence[float]] = None
    bounds: Bounds = None
    check_aliasing: bool = True
    normalized: Optional[float] = None
    decay: float = 1.0
    decay_floor: float = 0.1
    max_step: Optional[Sequence[float]] = None
    curvature: Optional[Tuple[Sequence, Sequence]] = None

    variant = "filtered_es"
    equation = ("discrete ES with washout and low-pass filters (Krstic and Wang 2000; Ariyur and Krstic 2003), "
                "not in the paper")
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "gamma", "omega"), ("delta0",), t_f_required=True)
        if self.normalized is not None:
            object.__setattr__(self, "normalized", _scalar(self.normalized, "normalized", "Polyak step's "
                                                           "regularization eps", 0.0, math.inf, False))
        _check_decay(self)
        if self.max_step is not None:
            object.__setattr__(self, "max_step", _vector(self.max_step, len(self.a), "max_step"))
        if self.curvature is not None:
            if self.normalized is not None:
                raise DesignError("MES curvature (a Newton step with the model's curvature) and normalized (Polyak's "
                                  "step) are two steps: give one")
            object.__setattr__(self, "curvature", _curvature_table(self.curvature, len(self.a)))


def _curvature_table(value, n: int) -> Tuple[Tuple[Tuple[float, ...], ...], Tuple[Tuple[float, ...], ...]]:
    """``(points, values)``: n rows of L numbers each, points increasing, values positive; else a DesignError."""
    try:
        pts, vals = value
        P = np.atleast_2d(np.asarray(pts, dtype=float))
        V = np.atleast_2d(np.asarray(vals, dtype=float))
    except (TypeError, ValueError):
        raise DesignError(f"MES curvature must be (points, values), one list of numbers per parameter, got "
                          f"{value!r}") from None
    if P.shape != V.shape or P.shape[0] != n or P.shape[1] < 1:
        raise DesignError(f"MES curvature: points {list(P.shape)} and values {list(V.shape)} must both be {n} rows "
                          "(one per parameter) of the same L >= 1 entries")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(V))) or np.any(V <= 0) or np.any(np.diff(P, axis=1) <= 0):
        raise DesignError("MES curvature: points must be finite and increasing, values finite and positive (the "
                          f"cost's curvature), got points {P.tolist()} and values {V.tolist()}")
    return tuple(tuple(float(v) for v in r) for r in P), tuple(tuple(float(v) for v in r) for r in V)


def _pwl(x, pts, vals):
    """``vals`` interpolated linearly at ``x`` over ``pts`` (constant beyond the ends), an SX expression."""
    out = vals[0] + 0 * x
    for j in range(len(pts) - 1):
        seg = vals[j] + (vals[j + 1] - vals[j]) * (x - pts[j]) / (pts[j + 1] - pts[j])
        out = ca.if_else(x >= pts[j], seg, out)
    return ca.if_else(x >= pts[-1], vals[-1], out)


def _curvature_at(th, table, n: int):
    """The curvature table ``(points, values)`` interpolated at each entry of the centre ``th`` (an SX column)."""
    return ca.vertcat(*[_pwl(th[i], table[0][i], table[1][i]) for i in range(n)])


def _washout_re(wv, t_f, h):
    """``Re G_h(e^{j omega t_f})``, ``G_h(z) = (z - 1) / (z - 1 + h)``, in real arithmetic (symbols or numbers)."""
    nr, ni = ca.cos(wv * t_f) - 1, ca.sin(wv * t_f)
    dr = nr + h
    return (nr * dr + ni * ni) / (dr * dr + ni * ni)


def _check_decay(spec) -> None:
    """``decay`` in (0, 1] and ``decay_floor`` in (0, 1], as floats."""
    object.__setattr__(spec, "decay", _scalar(spec.decay, "decay", "dither's decay per cycle", 0.0, 1.0, True))
    object.__setattr__(spec, "decay_floor", _scalar(spec.decay_floor, "decay_floor", "decaying dither's floor "
                                                    "(a fraction of a)", 0.0, 1.0, True))


@dataclass(frozen=True)
class NewtonMES:
    """Newton-based ES with a Riccati filter (Ghaffari, Krstic and Nesic 2012), discrete form, not in the paper.

    Parameters
    ----------
    a, omega : sequence of float
        Dither amplitudes and frequencies, one per parameter, positive.
    gamma : float
        Newton step (> 0; ``0 < gamma <= 1`` typical): the rate, independent of the curvature.
    t_f : float
        Cycle time.
    h, l : float
        Washout (``0 < h < 2``) and low-pass (``0 < l <= 1``) constants, as :class:`FilteredMES`.
    r : float
        Riccati filter rate, ``0 < r < 1``.
    Gamma0 : n x n array, optional
        Initial inverse-Hessian estimate, symmetric positive definite (identity).
    delta0 : sequence of float, optional
        Initial centre ``th`` and estimate (zeros). As :class:`FilteredMES`.
    bounds : (lo, hi), optional
        Box on the estimate. As :class:`FilteredMES`.
    check_aliasing : bool
        Check the sampled frequency conditions. As :class:`FilteredMES`.
    decay, decay_floor : float
        A decaying dither, as :class:`FilteredMES`; the demodulation (``M``,
        ``N``) uses the amplitude of the cycle it demodulates.
    regularization : float, optional
        Beyond Ghaffari et al.: a regularized Newton step that cannot diverge
        on a poor Hessian estimate. With ``eps`` (> 0, in the unit of the
        Hessian of J) the step is ``d = (sym(Hh) + eps I)^-1 g`` in place of
        the Riccati filter's ``Gam g`` (``Gam`` then records that inverse;
        ``r`` is unused), and ``d = g / eps``, a gradient step, wherever ``g'
        d <= 0`` (an indefinite estimate would climb). None (default): the
        Riccati filter of the literature, which diverges when ``Hh`` is not
        positive definite.
    max_step : sequence of float, optional
        A trust box on the step, one bound per parameter (> 0): the step
        ``gamma d`` is scaled down, its direction kept, until no entry exceeds
        ``max_step_i c_(k+1)`` (``c`` the decaying dither's factor, 1 without
        a decay; with ``regularization``, a Newton ES whose estimate moves at
        most ``max_step`` per cycle).

    Raises
    ------
    DesignError
        A vector that is not a non-empty list of finite real numbers, vectors
        of different lengths, a non-positive amplitude, gain or frequency, a
        bad ``t_f``, a non-positive ``gamma``, ``h``, ``l`` or ``r`` out of
        range, a ``Gamma0`` that is not symmetric positive definite, bad
        bounds, a bad ``decay``, ``decay_floor``, ``regularization`` or
        ``max_step``, or violated frequency conditions, the aliasing one
        included when checked.
    """

    a: Sequence[float]
    gamma: float
    omega: Sequence[float]
    t_f: float
    h: float = 0.5
    l: float = 1.0  # noqa: E741
    r: float = 0.1
    Gamma0: Optional[Sequence[Sequence[float]]] = None
    delta0: Optional[Sequence[float]] = None
    bounds: Bounds = None
    check_aliasing: bool = True
    decay: float = 1.0
    decay_floor: float = 0.1
    regularization: Optional[float] = None
    max_step: Optional[Sequence[float]] = None

    variant = "newton_es"
    equation = "Newton-based ES with a Riccati filter (Ghaffari, Krstic and Nesic 2012), not in the paper"
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "omega"), ("delta0",), t_f_required=True)
        _check_decay(self)
        if self.regularization is not None:
            object.__setattr__(self, "regularization", _scalar(self.regularization, "regularization", "Newton "
                                                               "step's regularization eps", 0.0, math.inf, False))
        if self.max_step is not None:
            object.__setattr__(self, "max_step", _vector(self.max_step, len(self.a), "max_step"))


MESSpec = Union[ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, FilteredMES, NewtonMES]
_DISCRETE = (DiscreteMES, DiscreteMESGen, FilteredMES, NewtonMES)
_CONTINUOUS = (ContinuousMES, ContinuousMESGen)
#: The ranges of the filters' constants: (name, what, low, high, high included).
_SCALARS = (("h", "washout", 0.0, 2.0, False), ("l", "low-pass", 0.0, 1.0, True),
            ("r", "Riccati rate", 0.0, 1.0, False))


def _check_spec(spec, vectors: Tuple[str, ...], optional: Tuple[str, ...], t_f_required: bool) -> None:
    """What an MES spec can say wrong about itself: numbers, finiteness, lengths, types, signs, frequencies.

    Amplitudes, gains and frequencies must be positive, ``t_f`` too, and the
    frequencies must meet the lemma's conditions (and, for the discrete
    variants, the aliasing one) -- all checked here, when the spec is made
    (messages in the paper's subscripts, ``a_2``); so are the filters'
    constants, ``Gamma0`` and the bounds. Only the count against
    ``delta_hat`` waits for :func:`build_mes`, which checks everything again.
    """
    cls = type(spec).__name__
    n = None
    for name in vectors + optional:
        value = getattr(spec, name)
        if value is None and name in optional:
            continue
        vec = check_numbers(value, f"{cls}.{name}", DesignError)
        if n is None:
            n, first = len(vec), name
        elif len(vec) != n:
            raise DesignError(f"{cls}.{name} has {len(vec)} entries but {cls}.{first} has {n} (one per parameter)")
        object.__setattr__(spec, name, vec)
    t_f = spec.t_f
    if t_f is not None or t_f_required:
        if isinstance(t_f, (bool, np.bool_)) or not isinstance(t_f, numbers.Real) or not math.isfinite(t_f):
            raise DesignError(f"{cls}.t_f (cycle time) must be a positive number, got {t_f!r}")
    if not isinstance(getattr(spec, "check_aliasing", True), bool):
        raise DesignError(f"{cls}.check_aliasing must be True or False, got {spec.check_aliasing!r}")
    for name in vectors:
        vec = getattr(spec, name)
        bad = [j for j, v in enumerate(vec) if not v > 0]
        if bad:
            raise DesignError(f"MES {name}_{bad[0] + 1} = {vec[bad[0]]:g} must be positive")
    if isinstance(spec, NewtonMES):
        object.__setattr__(spec, "gamma", _scalar(spec.gamma, "gamma", "Newton step", 0.0, math.inf, False))
        if spec.Gamma0 is not None:
            object.__setattr__(spec, "Gamma0", tuple(map(tuple, _spd(spec.Gamma0, n))))
    for name, what, lo, hi, closed in _SCALARS:
        if hasattr(spec, name):
            object.__setattr__(spec, name, _scalar(getattr(spec, name), name, what, lo, hi, closed))
    if spec.bounds is not None:
        object.__setattr__(spec, "bounds", _bounds(spec.bounds, n))
    t_f = _t_f(spec.t_f, t_f_required)
    if t_f_required:
        check_frequencies(spec.omega, t_f, spec.check_aliasing, gen=isinstance(spec, DiscreteMESGen))
    else:
        check_frequencies(spec.omega)


def _scalar(value, name: str, what: str, lo: float, hi: float, closed: bool) -> float:
    """A filter constant in ``(lo, hi)`` (``(lo, hi]`` when ``closed``), else a DesignError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise DesignError(f"MES {name} ({what}) must be a number, got {value!r}")
    v = float(value)
    if not (lo < v and (v <= hi if closed else v < hi)):
        rng = "positive" if hi == math.inf else f"in {lo:g} < {name} {'<=' if closed else '<'} {hi:g}"
        raise DesignError(f"MES {name} = {v:g} ({what}) must be {rng}")
    return v


def _spd(value, n: Optional[int]) -> np.ndarray:
    """``Gamma0`` as an n x n symmetric positive definite array, else a DesignError."""
    check_numbers(value, "NewtonMES.Gamma0", DesignError)
    G = np.asarray(value, dtype=float)
    if n is not None and G.shape != (n, n):
        raise DesignError(f"NewtonMES.Gamma0 has shape {G.shape} but must be {n} x {n} (one row per parameter)")
    if not np.allclose(G, G.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(G))))):
        raise DesignError("NewtonMES.Gamma0 must be symmetric")
    lam = float(np.min(np.linalg.eigvalsh(G)))
    if not lam > 0:
        raise DesignError(f"NewtonMES.Gamma0 must be positive definite (smallest eigenvalue {lam:g})")
    return G


def _bounds(value, n: Optional[int]) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
    """``(lo, hi)``: two finite vectors of ``n`` entries with ``lo_i < hi_i``, else a DesignError."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or len(value) != 2:
        raise DesignError(f"MES bounds must be a pair (lo, hi) of lists, got {value!r}")
    lo, hi = (check_numbers(v, f"MES bounds {w}", DesignError) for v, w in zip(value, ("lo", "hi")))
    for v, w in ((lo, "lo"), (hi, "hi")):
        if n is not None and len(v) != n:
            raise DesignError(f"MES bounds {w} has {len(v)} entries but delta_hat has {n} (one per parameter)")
    if len(lo) != len(hi):
        raise DesignError(f"MES bounds lo has {len(lo)} entries but hi has {len(hi)}")
    for i, (u, v) in enumerate(zip(lo, hi)):
        if not u < v:
            raise DesignError(f"MES bounds lo_{i + 1} = {u:g} must be below hi_{i + 1} = {v:g}")
    return lo, hi


@dataclass(frozen=True)
class MESModel:
    """A built MES estimator.

    Discrete variants: ``step(k, J, state) -> (state_next, delta_hat)``, where
    ``delta_hat`` is the estimate for cycle ``k + 1``. Every variant has
    ``rhs(t, state, J) -> dstate`` and ``output(t, state) -> delta_hat``: the
    continuous law itself, or for a discrete variant the continuous law it
    discretizes (see the module docstring), for users who integrate on target.
    ``bounds``: the box ``(lo, hi)`` on the estimate, or None; ``state_layout``:
    the blocks of the state when it is more than one vector (new variants), or None.

    Made by :func:`build_mes`.

    Parameters
    ----------
    variant : str
        ``"mes"``, ``"esa_gen"``, ``"esa"``, ``"esa_gen_discrete"``, ``"filtered_es"`` or ``"newton_es"``.
    equation : str
        The law's equation or reference, e.g. ``"discrete eq. esa_gen (Sec. 5.4)"``.
    kind : {"discrete", "continuous"}
        Whether the law updates once per cycle (``step``) or is integrated (``rhs``).
    n_params : int
        Number of estimated parameters (entries of ``delta_hat``).
    params : tuple of (str, tuple of float)
        The tuning, name and values, e.g. ``(("alpha", ...), ("kappa", ...), ("omega", ...))``.
    t_f : float or None
        Cycle time (None for a continuous law that does not fix it).
    initial_state : tuple of float
        The estimator's state at the start.
    initial_delta_hat : tuple of float
        The estimate the first cycle runs with.
    step : casadi.Function, optional
        Discrete variants: ``(k, J, state) -> (state_next, delta_hat)``.
    rhs : casadi.Function, optional
        ``(t, state, J) -> dstate``, the continuous law.
    output : casadi.Function, optional
        ``(t, state) -> delta_hat``.
    bounds : (tuple of float, tuple of float), optional
        The box ``(lo, hi)`` on the estimate.
    state_layout : str, optional
        The blocks of the state (filtered and Newton ES).
    """

    variant: str
    equation: str
    kind: str
    n_params: int
    params: Tuple[Tuple[str, Tuple[float, ...]], ...]
    t_f: Optional[float]
    initial_state: Tuple[float, ...]
    initial_delta_hat: Tuple[float, ...]
    step: Optional[ca.Function] = field(default=None, repr=False)
    rhs: Optional[ca.Function] = field(default=None, repr=False)
    output: Optional[ca.Function] = field(default=None, repr=False)
    bounds: Optional[Tuple[Tuple[float, ...], Tuple[float, ...]]] = None
    state_layout: Optional[str] = None

    def param(self, name: str) -> Tuple[float, ...]:
        return dict(self.params)[name]

    def to_dict(self) -> dict:
        out = {
            "variant": self.variant,
            "equation": self.equation,
            "kind": self.kind,
            "n_params": self.n_params,
            **{k: list(v) for k, v in self.params},
            "t_f": self.t_f,
            "initial_state": list(self.initial_state),
            "initial_delta_hat": list(self.initial_delta_hat),
        }
        if self.bounds is not None:
            out["bounds"] = {"lo": list(self.bounds[0]), "hi": list(self.bounds[1])}
        if self.state_layout is not None:
            out["state_layout"] = self.state_layout
        return out


def _vector(values, n: int, what: str, positive: bool = True) -> Tuple[float, ...]:
    if values is None or isinstance(values, (str, bytes)):
        raise DesignError(f"MES {what} must be a list of {n} numbers")
    try:
        arr = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise DesignError(f"MES {what} must be numbers, got {values!r}") from None
    if arr.size != n:
        raise DesignError(f"MES {what} has {arr.size} entries but delta_hat has {n} (one per estimated parameter)")
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"MES {what} must be finite, got {list(arr)}")
    if positive and np.any(arr <= 0):
        j = int(np.flatnonzero(arr <= 0)[0])
        raise DesignError(f"MES {what}_{j + 1} = {arr[j]:g} must be positive")
    return tuple(float(v) for v in arr)


def _t_f(value, required: bool) -> Optional[float]:
    if value is None and not required:
        return None
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise DesignError(f"MES t_f (cycle time) must be a positive number, got {value!r}")
    return float(value)


def build_mes(spec: MESSpec, n_params: int) -> MESModel:
    """Check an MES spec against ``n_params`` estimated parameters and build its functions.

    Parameters
    ----------
    spec : ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, FilteredMES or NewtonMES
        The estimator's tuning.
    n_params : int
        Number of estimated parameters (``Controller.n_params``), at least 1.

    Returns
    -------
    MESModel
        The estimator's step (discrete variants), continuous law and initial state.

    Raises
    ------
    DesignError
        Wrong number of amplitudes/frequencies/bounds for ``delta_hat``, non-positive
        amplitudes, gains or ``t_f``, or violated frequency conditions.

    Examples
    --------
    >>> import esiac_sym as es
    >>> mes = es.build_mes(es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0), 1)
    >>> state_next, delta_hat = mes.step(0, 1.0, mes.initial_state)  # k, J(k), state
    >>> round(float(delta_hat), 6)
    0.629285
    """
    if n_params < 1:
        raise DesignError("MES needs at least one parameter to estimate (the design has no uncertainty)")
    n = n_params
    if not isinstance(spec, _DISCRETE + _CONTINUOUS):
        raise DesignError(
            "mes must be ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, FilteredMES or NewtonMES, "
            f"got {type(spec).__name__}"
        )
    t_f = _t_f(spec.t_f, isinstance(spec, _DISCRETE))
    w = _vector(spec.omega, n, "omega")
    bounds = None if spec.bounds is None else _bounds(spec.bounds, n)
    P = _projector(bounds)
    if isinstance(spec, (FilteredMES, NewtonMES)):
        return _build_filtered(spec, n, t_f, w, bounds, P)
    J = ca.SX.sym("J")
    wv = ca.DM(w)
    if isinstance(spec, DiscreteMES):
        a = _vector(spec.a, n, "a")
        check_frequencies(w, t_f, spec.check_aliasing)
        x0 = P(_vector(spec.x0 if spec.x0 is not None else [0.0] * n, n, "x0", positive=False))
        d0 = P(_vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False))
        k = ca.SX.sym("k")
        xs = ca.SX.sym("state", n)
        x_next, d_next = _esa_next(k, J, xs, ca.DM(a), wv, t_f, P)
        step = ca.Function("mes_step", [k, J, xs], [x_next, d_next], ["k", "J", "state"], ["state_next", "delta_hat"])
        rhs, out = _continuous("mes", a, None, w, n, bounds)
        return MESModel(spec.variant, spec.equation, spec.kind, n, (("a", a), ("omega", w)), t_f, x0, d0,
                        step=step, rhs=rhs, output=out, bounds=bounds)
    if isinstance(spec, DiscreteMESGen):
        al = _vector(spec.alpha, n, "alpha")
        ka = _vector(spec.kappa, n, "kappa")
        check_frequencies(w, t_f, spec.check_aliasing, gen=True)
        d0 = P(_vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False))
        k = ca.SX.sym("k")
        ds = ca.SX.sym("state", n)
        d_next = _esa_gen_next(k, J, ds, ca.DM(al), ca.DM(ka), wv, t_f, P)
        step = ca.Function("mes_step", [k, J, ds], [d_next, d_next], ["k", "J", "state"], ["state_next", "delta_hat"])
        rhs, out = _continuous("esa_gen", al, ka, w, n, bounds)
        return MESModel(spec.variant, spec.equation, spec.kind, n, (("alpha", al), ("kappa", ka), ("omega", w)),
                        t_f, d0, d0, step=step, rhs=rhs, output=out, bounds=bounds)
    check_frequencies(w)
    if isinstance(spec, ContinuousMES):
        a = _vector(spec.a, n, "a")
        x0 = P(_vector(spec.x0 if spec.x0 is not None else [0.0] * n, n, "x0", positive=False))
        rhs, out = _continuous("mes", a, None, w, n, bounds)
        d0 = P(tuple(float(v) for v in np.asarray(x0) - np.asarray(a)))
        params = (("a", a), ("omega", w))
    else:
        a = _vector(spec.a, n, "a")
        kk = _vector(spec.k, n, "k")
        x0 = P(_vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False))
        rhs, out = _continuous("esa_gen", a, kk, w, n, bounds)
        d0 = x0
        params = (("a", a), ("k", kk), ("omega", w))
    return MESModel(spec.variant, spec.equation, spec.kind, n, params, t_f, x0, d0, rhs=rhs, output=out,
                    bounds=bounds)


def _esa_next(k, J, xs, av, wv, t_f, P):
    """Eq. ``esa``: ``x(k+1)`` and ``D^(k+1)`` (numbers or symbols for ``a``, ``w``)."""
    x_next = P(xs + av * t_f * ca.sin(wv * t_f * k + math.pi / 2) * J)
    return x_next, P(x_next + av * ca.sin(wv * t_f * k - math.pi / 2))


def _esa_gen_next(k, J, ds, al, ka, wv, t_f, P):
    """The discrete eq. ``esa_gen``: ``D^(k+1)`` (numbers or symbols for ``alpha``, ``kappa``, ``w``)."""
    sw = ca.sqrt(wv)
    return P(ds + t_f * (al * sw * ca.cos(wv * t_f * k) - ka * sw * ca.sin(wv * t_f * k) * J))


def _filtered_blocks(s, n: int, newton: bool):
    """The blocks of a filtered or Newton ES state (see the module docstring)."""
    n_s = s.numel()
    th, second, jf = s[:n], s[n:2 * n], s[n_s - 1]
    if not newton:
        return th, second, jf
    nn = n * n
    return (th, second, ca.reshape(s[2 * n:2 * n + nn], n, n), ca.reshape(s[2 * n + nn:2 * n + 2 * nn], n, n), jf)


def _newton_demod(sn, av, a, n: int):
    """``M`` and ``N`` of the Newton ES for the dither sines ``sn`` (``a``: numbers or symbols, entry by entry)."""
    M = (2.0 / av) * sn
    N = ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            N[i, j] = (16.0 / a[i] ** 2) * (sn[i] ** 2 - 0.5) if i == j else (4.0 / (a[i] * a[j])) * sn[i] * sn[j]
    return M, N


def dither_factor(k, decay):
    """The decaying dither's factor at cycle ``k``, ``f + (1 - f) rho^k`` (1 without a decay, ``decay`` None);
    ``k`` a number, a NumPy array or a CasADi symbol, ``decay`` the ``(rho, f)`` of :func:`decay_of`."""
    if decay is None:
        return 1.0
    rho, floor = decay
    return floor + (1.0 - floor) * rho ** k


def _trust(step, max_step, scale=1.0):
    """``step`` scaled down (direction kept) so that no entry exceeds ``max_step scale`` (None: unchanged)."""
    if max_step is None:
        return step
    m = ca.DM(max_step) * scale
    worst = ca.mmax(ca.fabs(step) / m)
    return step * ca.if_else(worst > 1, 1 / worst, 1)


def _regularized_newton(H, g, eps, n: int):
    """``(G, d)``: ``G = (sym(H) + eps I)^-1`` and ``d = G g``, or the gradient ``g / eps`` where ``G g`` is not a
    descent direction (an indefinite estimate)."""
    G = ca.solve(0.5 * (H + H.T) + eps * ca.SX.eye(n), ca.SX.eye(n))
    d = ca.mtimes(G, g)
    return G, ca.if_else(ca.dot(g, d) > 0, d, g / eps)


def _filtered_next(k, J, s, n: int, newton: bool, av, a, wv, t_f, gamma, h, lp, r, P, eps=None, decay=None,
                   reg=None, max_step=None, curvature=None):
    """One step of the filtered or Newton ES: ``(state(k+1), D^(k+1))`` (numbers or symbols for the constants);
    ``eps``: the filtered ES with Polyak's normalized step (:class:`FilteredMES` ``normalized``); ``decay``:
    ``(rho, floor)`` of a decaying dither; ``reg``, ``max_step``: the Newton ES's regularized step and the
    trust box (:class:`NewtonMES` ``regularization``, ``max_step``); ``curvature``: the filtered ES's table
    (points, values) of :class:`FilteredMES` ``curvature``."""
    b = _filtered_blocks(s, n, newton)
    jk = ca.if_else(k == 0, J, b[-1])
    eta = J - jk
    jf_next = jk + h * eta
    sn = ca.sin(wv * t_f * k)
    c_k = dither_factor(k, decay)  # the amplitude that produced J(k) is c_k a
    if newton:
        M, N = _newton_demod(sn, av * c_k, [ai * c_k for ai in a], n)
        g_next = b[1] + lp * (M * eta - b[1])
        H_next = b[2] + lp * (N * eta - b[2])
        if reg is None:
            G_next = b[3] + r * (b[3] - ca.mtimes([b[3], H_next, b[3]]))
            d = ca.mtimes(G_next, g_next)
        else:  # regularized: Gam is the inverse the step used, (sym(Hh) + eps I)^-1
            G_next, d = _regularized_newton(H_next, g_next, reg, n)
        th_next = P(b[0] - _trust(gamma * d, max_step, dither_factor(k + 1, decay)))
        s_next = ca.vertcat(th_next, g_next, ca.vec(H_next), ca.vec(G_next), jf_next)
    else:
        xi_next = b[1] + lp * (eta * sn / c_k - b[1])  # in the unit of the undecayed dither: gamma keeps its meaning
        if curvature is not None:  # Newton with the model's curvature at the centre: gamma a rate per iteration
            step = gamma * 2 * xi_next / (av * _washout_re(wv, t_f, h) * _curvature_at(b[0], curvature, n))
        elif eps is None:
            step = gamma * xi_next
        else:  # Polyak: the step J_f g / |g|^2 (regularized), g = 2 xi / a the gradient estimate
            g = 2 * xi_next / av
            step = gamma * jf_next * g / (ca.sumsqr(g) + eps ** 2)
        th_next = P(b[0] - _trust(step, max_step, dither_factor(k + 1, decay)))
        s_next = ca.vertcat(th_next, xi_next, jf_next)
    return s_next, P(th_next + av * dither_factor(k + 1, decay) * ca.sin(wv * t_f * (k + 1)))


#: The run-time constants of each discrete variant's step, in order (each of length n, or 1 for a scalar),
#: then the box ``lo``, ``hi`` (n each): the layout of :func:`parametric_step`'s ``p``.
PARAMETRIC_LAYOUT = {
    "esa": (("a", "n"), ("omega", "n")),
    "esa_gen_discrete": (("alpha", "n"), ("kappa", "n"), ("omega", "n")),
    "filtered_es": (("a", "n"), ("gamma", "n"), ("omega", "n"), ("h", 1), ("l", 1)),
    "newton_es": (("a", "n"), ("gamma", 1), ("omega", "n"), ("h", 1), ("l", 1), ("r", 1)),
}


@dataclass(frozen=True)
class ParametricStep:
    """A discrete MES step whose constants are an input: ``step(k, J, state, p) -> (state_next, delta_hat)``.

    ``layout``: ``(name, size)`` blocks of ``p`` in order, the estimator's
    constants then ``lo`` and ``hi`` (the box on the estimate; ``-inf``/``inf``
    where the design has none); ``values``: the design's ``p``. With ``values``
    it computes what :attr:`MESModel.step` computes (the same expressions, the
    constants read from ``p``; a box of infinities is the identity), so the
    numbers can be changed at run time without regenerating code.
    """

    function: ca.Function = field(repr=False)
    layout: Tuple[Tuple[str, int], ...]
    values: Tuple[float, ...]


def parametric_step(model: "MESModel") -> ParametricStep:
    """The step of a discrete MES with its constants as the input ``p`` (see :class:`ParametricStep`).

    Raises
    ------
    DesignError
        For a continuous MES (no step).
    """
    if model.kind != "discrete" or model.variant not in PARAMETRIC_LAYOUT:
        raise DesignError(f"the MES {model.variant} ({model.equation}) is continuous: it has no step whose "
                          "constants could be read at run time")
    n = model.n_params
    layout = [(name, n if size == "n" else 1) for name, size in PARAMETRIC_LAYOUT[model.variant]]
    layout += [("lo", n), ("hi", n)]
    values: List[float] = []
    for name, size in layout[:-2]:
        v = model.param(name)
        if len(v) != size:
            raise DesignError(f"internal: MES constant {name} has {len(v)} entries, the layout {size}")
        values += [float(x) for x in v]
    lo, hi = model.bounds if model.bounds is not None else ((-math.inf,) * n, (math.inf,) * n)
    values += [float(x) for x in lo] + [float(x) for x in hi]
    p = ca.SX.sym("p", len(values))
    blocks, off = {}, 0
    for name, size in layout:
        blocks[name] = p[off:off + size]
        off += size

    def P(v):  # the box, NaN-preserving (fmin/fmax would replace a NaN by a bound)
        lo, hi = blocks["lo"], blocks["hi"]
        return ca.if_else(v < lo, lo, ca.if_else(v > hi, hi, v))

    k, J = ca.SX.sym("k"), ca.SX.sym("J")
    s = ca.SX.sym("state", len(model.initial_state))
    t_f, wv = model.t_f, blocks["omega"]
    if model.variant == "esa":
        s_next, d_next = _esa_next(k, J, s, blocks["a"], wv, t_f, P)
    elif model.variant == "esa_gen_discrete":
        s_next = d_next = _esa_gen_next(k, J, s, blocks["alpha"], blocks["kappa"], wv, t_f, P)
    else:
        newton = model.variant == "newton_es"
        av = blocks["a"]
        rec = dict(model.params)
        reg = rec.get("regularization") if newton else None
        s_next, d_next = _filtered_next(k, J, s, n, newton, av, [av[i] for i in range(n)], wv, t_f,
                                        blocks["gamma"], blocks["h"], blocks["l"], blocks["r"] if newton else None, P,
                                        None if newton else _normalized(model), decay_of(rec),
                                        None if reg is None else float(reg[0]), rec.get("max_step"),
                                        curvature_of(rec, n))
    f = ca.Function("mes_step_p", [k, J, s, p], [s_next, d_next], ["k", "J", "state", "p"],
                    ["state_next", "delta_hat"])
    return ParametricStep(function=f, layout=tuple(layout), values=tuple(values))


def estimate_centre(model: "MESModel", delta_hat) -> Optional[np.ndarray]:
    """The estimates without their dither, one row per cycle ``k = 0, 1, ...`` (filtered and Newton ES).

    ``th(k) = D^(k) - a c_k sin(theta k)`` (``c_k`` the decaying dither's factor, 1 without a decay): the
    centre the estimator moves, which the dither oscillates about. A row is NaN where the box clipped
    ``D^(k)`` (the dither is then not recoverable). None for the other variants (their dither is inside
    the state: eq. ``esa_gen``; or a continuous law).
    """
    if model.variant not in ("filtered_es", "newton_es") or model.t_f is None:
        return None
    dh = np.atleast_2d(np.asarray(delta_hat, dtype=float))
    if dh.size == 0:
        return dh.reshape(0, model.n_params)
    k = np.arange(dh.shape[0])[:, None]
    c = dither_factor(k, decay_of(dict(model.params)))
    a, w = np.asarray(model.param("a")), np.asarray(model.param("omega"))
    out = dh - a * c * np.sin(w * model.t_f * k)
    if model.bounds is not None:
        lo, hi = (np.asarray(b, dtype=float) for b in model.bounds)
        clipped = np.any((dh <= lo) | (dh >= hi), axis=1)
        out[clipped] = np.nan
    return out


def _compile_time(spec, n: int) -> dict:
    """The compile-time choices beyond the literature's filters that a spec sets (None where it does not): the
    decaying dither (``decay``, ``decay_floor``, recorded only with ``decay < 1``), and the Newton ES's
    ``regularization`` and ``max_step``."""
    decaying = float(spec.decay) < 1.0
    out = {"decay": (float(spec.decay),) if decaying else None,
           "decay_floor": (float(spec.decay_floor),) if decaying else None}
    if isinstance(spec, NewtonMES):
        out["regularization"] = None if spec.regularization is None else (float(spec.regularization),)
    out["max_step"] = None if spec.max_step is None else _vector(spec.max_step, n, "max_step")
    table = getattr(spec, "curvature", None)
    if table is not None:
        table = _curvature_table(table, n)
        out["curvature_points"] = tuple(v for row in table[0] for v in row)
        out["curvature_values"] = tuple(v for row in table[1] for v in row)
    return out


def curvature_of(params: dict, n: int):
    """The curvature table ``(points, values)`` (n rows each) from recorded params, or None."""
    pts = params.get("curvature_points")
    if pts is None:
        return None
    L = len(pts) // n
    vals = params["curvature_values"]
    return (tuple(tuple(pts[i * L:(i + 1) * L]) for i in range(n)), tuple(tuple(vals[i * L:(i + 1) * L])
                                                                         for i in range(n)))


def decay_of(params: dict):
    """``(rho, floor)`` of a decaying dither from recorded params (None: a constant dither)."""
    rho = params.get("decay")
    return None if rho is None else (float(rho[0]), float(params["decay_floor"][0]))


def _normalized(model) -> Optional[float]:
    """The Polyak step's regularization of a filtered ES model (None: the gradient step)."""
    v = dict(model.params).get("normalized")
    return None if v is None else float(v[0])


def _projector(bounds):
    """``P``: the identity without bounds, else ``min(max(v, lo), hi)`` on SX vectors and on tuples of floats."""
    if bounds is None:
        return lambda v: v
    lo, hi = (np.asarray(b, dtype=float) for b in bounds)

    def proj(v):
        if isinstance(v, tuple):
            return tuple(float(x) for x in np.minimum(np.maximum(np.asarray(v, dtype=float), lo), hi))
        return ca.fmin(ca.fmax(v, ca.DM(lo)), ca.DM(hi))

    return proj


def _freeze_at_bounds(centre: ca.SX, rate: ca.SX, bounds) -> ca.SX:
    """The projection operator of a continuous law: entry i of ``rate`` is 0 where it would leave the box."""
    if bounds is None:
        return rate
    lo, hi = ca.DM(bounds[0]), ca.DM(bounds[1])
    out = ca.logic_or(ca.logic_and(centre >= hi, rate > 0), ca.logic_and(centre <= lo, rate < 0))
    return ca.if_else(out, 0, rate)


def _continuous(variant: str, a, k, w, n: int, bounds=None) -> Tuple[ca.Function, ca.Function]:
    """``rhs(t, state, J)`` and ``output(t, state)`` of eq. ``mes`` or eq. ``esa_gen``."""
    t = ca.SX.sym("t")
    s = ca.SX.sym("state", n)
    J = ca.SX.sym("J")
    wv, av = ca.DM(w), ca.DM(a)
    P = _projector(bounds)
    if variant == "mes":
        rhs = av * ca.sin(wv * t + math.pi / 2) * J
        out = s + av * ca.sin(wv * t - math.pi / 2)
    else:
        sw = ca.sqrt(wv)
        rhs = av * sw * ca.cos(wv * t) - ca.DM(k) * sw * ca.sin(wv * t) * J
        out = s
    return (ca.Function("mes_rhs", [t, s, J], [_freeze_at_bounds(s, rhs, bounds)], ["t", "state", "J"], ["dstate"]),
            ca.Function("mes_output", [t, s], [P(out)], ["t", "state"], ["delta_hat"]))


def _build_filtered(spec, n: int, t_f: float, w, bounds, P) -> MESModel:
    """:class:`FilteredMES` and :class:`NewtonMES`: the step, the continuous counterpart and the initial state."""
    newton = isinstance(spec, NewtonMES)
    a = _vector(spec.a, n, "a")
    h = _scalar(spec.h, "h", "washout", 0.0, 2.0, False)
    lp = _scalar(spec.l, "l", "low-pass", 0.0, 1.0, True)
    check_frequencies(w, t_f, spec.check_aliasing)
    d0 = P(_vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False))
    av, wv = ca.DM(a), ca.DM(w)
    k, J, t = ca.SX.sym("k"), ca.SX.sym("J"), ca.SX.sym("t")
    if newton:
        gamma = _scalar(spec.gamma, "gamma", "Newton step", 0.0, math.inf, False)
        r = _scalar(spec.r, "r", "Riccati rate", 0.0, 1.0, False)
        G0 = np.eye(n) if spec.Gamma0 is None else _spd(spec.Gamma0, n)
        n_s = 2 * n + 2 * n * n + 1
        initial = d0 + (0.0,) * n + tuple(np.linalg.inv(G0).ravel(order="F")) + tuple(G0.ravel(order="F")) + (0.0,)
        params = (("a", a), ("gamma", (gamma,)), ("omega", w), ("h", (h,)), ("l", (lp,)), ("r", (r,)),
                  ("Gamma0", tuple(float(v) for v in G0.ravel())))
        layout = (f"[theta ({n}), gradient estimate ({n}), Hessian estimate ({n * n}, column-major), "
                  f"inverse-Hessian estimate ({n * n}, column-major), filtered J (1)]")
    else:
        gamma = ca.DM(_vector(spec.gamma, n, "gamma"))
        n_s = 2 * n + 1
        initial = d0 + (0.0,) * n + (0.0,)
        params = (("a", a), ("gamma", tuple(float(v) for v in np.array(gamma).ravel())), ("omega", w), ("h", (h,)),
                  ("l", (lp,)))
        layout = f"[theta ({n}), filtered gradient ({n}), filtered J (1)]"

    def blocks(s):
        return _filtered_blocks(s, n, newton)

    eps = None if newton else getattr(spec, "normalized", None)
    if eps is not None:
        params = params + (("normalized", (float(eps),)),)
    extras = _compile_time(spec, n)
    params = params + tuple((name, v) for name, v in extras.items() if v is not None)
    decay = decay_of(extras)
    reg, max_step = extras.get("regularization"), extras.get("max_step")
    reg = None if reg is None else reg[0]
    curvature = curvature_of(extras, n)
    # the step at cycle k
    s = ca.SX.sym("state", n_s)
    s_next, d_next = _filtered_next(k, J, s, n, newton, av, a, wv, t_f, gamma, h, lp, r if newton else None, P, eps,
                                    decay, reg, max_step, curvature)
    step = ca.Function("mes_step", [k, J, s], [s_next, d_next], ["k", "J", "state"], ["state_next", "delta_hat"])
    # the continuous counterpart: rates divided by t_f, sin(w t) for sin(theta k), the dither's factor at t / t_f
    s = ca.SX.sym("state", n_s)
    b = blocks(s)
    e = J - b[-1]
    sn = ca.sin(wv * t)
    c_t = dither_factor(t / t_f, decay)
    if newton:
        M, N = _newton_demod(sn, av * c_t, [ai * c_t for ai in a], n)
        if reg is None:
            d = ca.mtimes(b[3], b[1])
            G_rate = (r / t_f) * (b[3] - ca.mtimes([b[3], b[2], b[3]]))
        else:
            G_reg, d = _regularized_newton(b[2], b[1], reg, n)
            G_rate = (1 / t_f) * (G_reg - b[3])  # Gam follows the regularized inverse within a cycle
        dth = -(1 / t_f) * _trust(gamma * d, max_step, c_t)
        rest = ((lp / t_f) * (M * e - b[1]), ca.vec((lp / t_f) * (N * e - b[2])), ca.vec(G_rate))
    elif eps is not None:
        g = 2 * b[1] / av
        dth = -(1 / t_f) * _trust(gamma * b[-1] * g / (ca.sumsqr(g) + eps ** 2), max_step, c_t)
        rest = ((lp / t_f) * (e * sn / c_t - b[1]),)
    elif curvature is not None:
        Hc = _curvature_at(b[0], curvature, n)
        dth = -(1 / t_f) * _trust(gamma * 2 * b[1] / (av * _washout_re(wv, t_f, h) * Hc), max_step, c_t)
        rest = ((lp / t_f) * (e * sn / c_t - b[1]),)
    else:
        dth = -(1 / t_f) * _trust(gamma * b[1], max_step, c_t)
        rest = ((lp / t_f) * (e * sn / c_t - b[1]),)
    ds = ca.vertcat(_freeze_at_bounds(b[0], dth, bounds), *rest, (h / t_f) * e)
    rhs = ca.Function("mes_rhs", [t, s, J], [ds], ["t", "state", "J"], ["dstate"])
    out = ca.Function("mes_output", [t, s], [P(b[0] + av * c_t * sn)], ["t", "state"], ["delta_hat"])
    return MESModel(spec.variant, spec.equation, spec.kind, n, params, t_f, tuple(float(v) for v in initial), d0,
                    step=step, rhs=rhs, output=out, bounds=bounds, state_layout=layout)
