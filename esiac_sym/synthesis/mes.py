"""Design stage, step 3b: the multiparametric extremum-seeking (MES) estimators of the paper.

Four variants, one spec class each; ``i`` runs over the estimated parameters:

* :class:`ContinuousMES` -- eq. ``mes``:
  ``x_i' = a_i sin(w_i t + pi/2) J``, ``D^_i = x_i + a_i sin(w_i t - pi/2)``;
* :class:`ContinuousMESGen` -- eq. ``esa_gen``:
  ``D^_i' = a_i sqrt(w_i) cos(w_i t) - k_i sqrt(w_i) sin(w_i t) J``;
* :class:`DiscreteMES` -- eq. ``esa`` of the state-dependent example (Sec. 5.2),
  the discrete version of eq. ``mes`` with step ``t_f``:
  ``x_i(k+1) = x_i(k) + a_i t_f sin(w_i t_f k + pi/2) J(k)``,
  ``D^_i(k+1) = x_i(k+1) + a_i sin(w_i t_f k - pi/2)``;
* :class:`DiscreteMESGen` -- the discrete eq. ``esa_gen`` of the time-varying example (Sec. 5.4):
  ``D^_i(k+1) = D^_i(k) + t_f (a_i sqrt(w_i) cos(w_i t_f k) - k_i sqrt(w_i) sin(w_i t_f k) J(k))``.

``J(k)`` is the cost of cycle ``k``, run with ``D^(k)``. The paper starts
``x_i`` and ``D^_i`` at zero ("zero initial conditions"); both are parameters
(``x0``, ``delta0``). With ``x0 = 0`` the continuous eq. ``mes`` gives
``D^(0) = -a``, whereas Sec. 5.2 says ``D^`` starts at zero: the discrete
variant uses ``delta0`` (default 0) for the first cycle.

Checked when a spec is built: every vector a non-empty list of finite real
numbers, all of one length, ``t_f`` a finite number. Checked by
:func:`build_mes` (errors otherwise): one entry per estimated parameter;
positive amplitudes, gains and ``t_f``;
the frequency conditions of the lemmas, ``w_i != w_j`` and ``w_i + w_j != w_k``
(``i = j`` included); and, for the discrete variants, the same conditions on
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
from typing import Optional, Sequence, Tuple, Union

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.expressions import check_numbers

__all__ = ["ContinuousMES", "ContinuousMESGen", "DiscreteMES", "DiscreteMESGen", "MESSpec", "MESModel",
           "build_mes", "check_frequencies", "default_frequencies"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ContinuousMES:
    """Eq. ``mes``: dither amplitudes ``a``, frequencies ``omega`` [rad/s]; ``x0`` initial state (0)."""

    a: Sequence[float]
    omega: Sequence[float]
    x0: Optional[Sequence[float]] = None
    t_f: Optional[float] = None

    variant = "mes"
    equation = "eq. mes"
    kind = "continuous"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "omega"), ("x0",), t_f_required=False)


@dataclass(frozen=True)
class ContinuousMESGen:
    """Eq. ``esa_gen``: amplitudes ``a``, gains ``k``, frequencies ``omega``; ``delta0`` initial estimate (0)."""

    a: Sequence[float]
    k: Sequence[float]
    omega: Sequence[float]
    delta0: Optional[Sequence[float]] = None
    t_f: Optional[float] = None

    variant = "esa_gen"
    equation = "eq. esa_gen"
    kind = "continuous"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "k", "omega"), ("delta0",), t_f_required=False)


@dataclass(frozen=True)
class DiscreteMES:
    """Eq. ``esa`` (Sec. 5.2, Table 2): amplitudes ``a``, frequencies ``omega``, cycle time ``t_f``."""

    a: Sequence[float]
    omega: Sequence[float]
    t_f: float
    x0: Optional[Sequence[float]] = None
    delta0: Optional[Sequence[float]] = None
    check_aliasing: bool = True

    variant = "esa"
    equation = "eq. esa (Sec. 5.2)"
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("a", "omega"), ("x0", "delta0"), t_f_required=True)


@dataclass(frozen=True)
class DiscreteMESGen:
    """Discrete eq. ``esa_gen`` (Sec. 5.4, Table 3): ``alpha``, ``kappa``, ``omega``, ``t_f``."""

    alpha: Sequence[float]
    kappa: Sequence[float]
    omega: Sequence[float]
    t_f: float
    delta0: Optional[Sequence[float]] = None
    check_aliasing: bool = True

    variant = "esa_gen_discrete"
    equation = "discrete eq. esa_gen (Sec. 5.4)"
    kind = "discrete"

    def __post_init__(self) -> None:
        _check_spec(self, ("alpha", "kappa", "omega"), ("delta0",), t_f_required=True)


MESSpec = Union[ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen]


def _check_spec(spec, vectors: Tuple[str, ...], optional: Tuple[str, ...], t_f_required: bool) -> None:
    """What an MES spec can say wrong about itself: numbers, finiteness, lengths, types, signs, frequencies.

    Amplitudes, gains and frequencies must be positive, ``t_f`` too, and the
    frequencies must meet the lemma's conditions (and, for the discrete
    variants, the aliasing one) -- all checked here, when the spec is made
    (messages in the paper's subscripts, ``a_2``). Only the count against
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
    t_f = _t_f(spec.t_f, t_f_required)
    if t_f_required:
        check_frequencies(spec.omega, t_f, spec.check_aliasing, gen=isinstance(spec, DiscreteMESGen))
    else:
        check_frequencies(spec.omega)


@dataclass(frozen=True)
class MESModel:
    """A built MES estimator.

    Discrete variants: ``step(k, J, state) -> (state_next, delta_hat)``, where
    ``delta_hat`` is the estimate for cycle ``k + 1``. Every variant has
    ``rhs(t, state, J) -> dstate`` and ``output(t, state) -> delta_hat``: the
    continuous law itself, or for a discrete variant the continuous law it
    discretizes (eq. ``mes`` for eq. ``esa``; eq. ``esa_gen`` with ``a = alpha``,
    ``k = kappa`` for the discrete ``esa_gen``), for users who integrate on target.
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

    def param(self, name: str) -> Tuple[float, ...]:
        return dict(self.params)[name]

    def to_dict(self) -> dict:
        return {
            "variant": self.variant,
            "equation": self.equation,
            "kind": self.kind,
            "n_params": self.n_params,
            **{k: list(v) for k, v in self.params},
            "t_f": self.t_f,
            "initial_state": list(self.initial_state),
            "initial_delta_hat": list(self.initial_delta_hat),
        }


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


def check_frequencies(omega: Sequence[float], t_f: Optional[float] = None, aliasing: bool = True,
                      gen: bool = False) -> None:
    """Raise DesignError unless ``w_i != w_j`` and ``w_i + w_j != w_k`` (and, sampled, the same).

    The first violation in the order ``i <= j``, then ``k`` is reported (one
    array operation per ``i``: memory O(n^2), fast for hundreds of parameters).
    """
    w = np.asarray(omega, dtype=float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(w))))
    n = w.size
    hit = _first(np.triu(np.abs(w[:, None] - w[None, :]) <= tol, 1))
    if hit is not None:
        i, j = hit
        raise DesignError(
            f"MES frequencies omega_{i + 1} = omega_{j + 1} = {w[i]:g}; the lemma needs omega_i != omega_j"
        )
    for i in range(n):
        hit = _first(np.abs(w[i] + w[i:, None] - w[None, :]) <= tol)
        if hit is not None:
            j, k = hit[0] + i, hit[1]
            raise DesignError(
                f"MES frequencies omega_{i + 1} + omega_{j + 1} = omega_{k + 1} "
                f"({w[i]:g} + {w[j]:g} = {w[k]:g}); the lemma needs omega_i + omega_j != omega_k"
            )
    if t_f is None or not aliasing:
        return
    theta = np.mod(w * t_f, _TWO_PI)
    folded = np.minimum(theta, _TWO_PI - theta)
    atol = 1e-9 * max(1.0, float(np.max(w)) * t_f)
    for i in range(n):
        if folded[i] <= atol or (gen and abs(folded[i] - math.pi) <= atol):
            raise DesignError(
                f"MES omega_{i + 1} t_f = {w[i] * t_f:g} rad is a multiple of {'pi' if gen else '2 pi'}: the "
                f"sampled dither is constant (sampled once per cycle of t_f = {t_f:g}); "
                "change omega or pass check_aliasing=False"
            )
    hit = _first(np.triu(np.abs(folded[:, None] - folded[None, :]) <= atol, 1))
    if hit is not None:
        i, j = hit
        raise DesignError(
            f"MES omega_{i + 1} = {w[i]:g} and omega_{j + 1} = {w[j]:g} alias to the same sampled frequency "
            f"{folded[i]:.6g} rad/iteration at t_f = {t_f:g}; change omega or pass check_aliasing=False"
        )
    for i in range(n):
        s = np.mod(theta[i] + theta[i:, None], _TWO_PI)  # (j, 1), j >= i
        near = np.zeros((n - i, n), dtype=bool)
        for target in (theta[None, :], _TWO_PI - theta[None, :]):
            d = np.abs(s - target)
            near |= np.minimum(d, _TWO_PI - d) <= atol
        hit = _first(near)
        if hit is not None:
            j, k = hit[0] + i, hit[1]
            raise DesignError(
                f"MES sampled frequencies (omega t_f mod 2 pi, t_f = {t_f:g}) of omega_{i + 1}, "
                f"omega_{j + 1} add up to that of omega_{k + 1}; change omega or pass check_aliasing=False"
            )


def _first(mask: np.ndarray) -> Optional[Tuple[int, int]]:
    """The first True entry of a 2-D mask in row-major order, or None."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return None
    r, c = np.unravel_index(int(idx[0]), mask.shape)
    return int(r), int(c)


#: The band of sampled frequencies ``theta = omega t_f mod 2 pi`` the default frequencies use (rad per cycle).
_THETA_LOW, _THETA_HIGH = 1.1, 1.9
#: Largest step between default sampled frequencies (0.4 rad: Table 3's 0.1 rad/s at t_f = 4).
_THETA_STEP = 0.4
#: Frequency the default frequencies are placed near (rad/s), as Table 3's 9.9, 9.8.
_OMEGA_NEAR = 9.8


def default_frequencies(n: int, t_f: float) -> Tuple[float, ...]:
    """Frequencies for ``n`` parameters that pass every check of :func:`check_frequencies` at ``t_f``.

    Construction: the sampled frequencies ``theta_i = theta_hi - i d`` with
    ``theta_hi = 1.9``, ``d = min(0.4, 0.8 / (n - 1))``, all in
    ``[1.1, 1.9]`` rad per cycle, and ``omega_i = (2 pi q + theta_i) / t_f``
    with the integer ``q >= 0`` that puts them near 9.8 rad/s, rounded to the
    fewest decimals that move each ``theta_i`` by at most ``e = d / 100``. At
    ``t_f = 4`` this is Table 3's ``9.9, 9.8, 9.7`` for ``n <= 3``, and ``n``
    points evenly spaced from 9.9 to 9.7 beyond.

    Why every condition holds, for any ``n`` and ``t_f`` (``theta'`` the
    rounded values, ``|theta' - theta| <= e``):

    * sampled distinct: ``|theta'_i - theta'_j| >= d - 2e > 0``, and each
      ``theta'`` lies in ``(0, pi)``, so folding into ``[0, pi]`` is the
      identity; nor is it 0 or ``pi`` (a constant dither);
    * sampled sums: ``theta'_i + theta'_j`` lies in ``[2.2 - 2e, 3.8 + 2e]``;
      it misses every ``theta'_k <= 1.9 + e`` (``2 theta_min > theta_max``) and
      every ``2 pi - theta'_k >= 2 pi - 1.9 - e = 4.38 - e``, and being below
      ``2 pi`` it does not wrap, so no sum is congruent to ``+-theta'_k``;
    * continuous: ``omega_i + omega_j - omega_k = (2 pi q + theta'_i + theta'_j
      - theta'_k) / t_f >= (2.2 - 1.9 - 3e) / t_f > 0``, and distinct
      ``theta'`` give distinct ``omega``.

    The margins (``d - 2e`` and 0.3 - 3e rad) exceed the checks' tolerances
    (``1e-9`` relative) unless ``n`` or ``t_f`` is astronomically large; then
    :func:`check_frequencies` says which condition failed.
    """
    if n < 1:
        return ()
    d = _THETA_STEP if n == 1 else min(_THETA_STEP, (_THETA_HIGH - _THETA_LOW) / (n - 1))
    q = max(0, round((_OMEGA_NEAR * t_f - 0.5 * (_THETA_LOW + _THETA_HIGH)) / _TWO_PI))
    # decimals: a rounding of omega by 0.5 10^-dec moves theta by 0.5 10^-dec t_f <= d / 100
    dec = max(0, math.ceil(math.log10(50.0 * t_f / d)))
    return tuple(round((_TWO_PI * q + _THETA_HIGH - i * d) / t_f, dec) for i in range(n))


def _t_f(value, required: bool) -> Optional[float]:
    if value is None and not required:
        return None
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise DesignError(f"MES t_f (cycle time) must be a positive number, got {value!r}")
    return float(value)


def build_mes(spec: MESSpec, n_params: int) -> MESModel:
    """Check an MES spec against ``n_params`` estimated parameters and build its functions.

    Raises
    ------
    DesignError
        Wrong number of amplitudes/frequencies for ``delta_hat``, non-positive
        amplitudes, gains or ``t_f``, or violated frequency conditions.
    """
    if n_params < 1:
        raise DesignError("MES needs at least one parameter to estimate (the design has no uncertainty)")
    n = n_params
    if isinstance(spec, (DiscreteMES, DiscreteMESGen)):
        t_f = _t_f(spec.t_f, True)
    elif isinstance(spec, (ContinuousMES, ContinuousMESGen)):
        t_f = _t_f(spec.t_f, False)
    else:
        raise DesignError(
            "mes must be ContinuousMES, ContinuousMESGen, DiscreteMES or DiscreteMESGen, "
            f"got {type(spec).__name__}"
        )
    w = _vector(spec.omega, n, "omega")
    J = ca.SX.sym("J")
    wv = ca.DM(w)
    if isinstance(spec, DiscreteMES):
        a = _vector(spec.a, n, "a")
        check_frequencies(w, t_f, spec.check_aliasing)
        x0 = _vector(spec.x0 if spec.x0 is not None else [0.0] * n, n, "x0", positive=False)
        d0 = _vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False)
        k = ca.SX.sym("k")
        xs = ca.SX.sym("state", n)
        av = ca.DM(a)
        x_next = xs + av * t_f * ca.sin(wv * t_f * k + math.pi / 2) * J
        d_next = x_next + av * ca.sin(wv * t_f * k - math.pi / 2)
        step = ca.Function("mes_step", [k, J, xs], [x_next, d_next], ["k", "J", "state"], ["state_next", "delta_hat"])
        rhs, out = _continuous("mes", a, None, w, n)
        return MESModel(spec.variant, spec.equation, spec.kind, n, (("a", a), ("omega", w)), t_f, x0, d0,
                        step=step, rhs=rhs, output=out)
    if isinstance(spec, DiscreteMESGen):
        al = _vector(spec.alpha, n, "alpha")
        ka = _vector(spec.kappa, n, "kappa")
        check_frequencies(w, t_f, spec.check_aliasing, gen=True)
        d0 = _vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False)
        k = ca.SX.sym("k")
        ds = ca.SX.sym("state", n)
        sw = ca.sqrt(wv)
        d_next = ds + t_f * (ca.DM(al) * sw * ca.cos(wv * t_f * k) - ca.DM(ka) * sw * ca.sin(wv * t_f * k) * J)
        step = ca.Function("mes_step", [k, J, ds], [d_next, d_next], ["k", "J", "state"], ["state_next", "delta_hat"])
        rhs, out = _continuous("esa_gen", al, ka, w, n)
        return MESModel(spec.variant, spec.equation, spec.kind, n, (("alpha", al), ("kappa", ka), ("omega", w)),
                        t_f, d0, d0, step=step, rhs=rhs, output=out)
    check_frequencies(w)
    if isinstance(spec, ContinuousMES):
        a = _vector(spec.a, n, "a")
        x0 = _vector(spec.x0 if spec.x0 is not None else [0.0] * n, n, "x0", positive=False)
        rhs, out = _continuous("mes", a, None, w, n)
        d0 = tuple(float(v) for v in np.asarray(x0) - np.asarray(a))
        params = (("a", a), ("omega", w))
    else:
        a = _vector(spec.a, n, "a")
        kk = _vector(spec.k, n, "k")
        x0 = _vector(spec.delta0 if spec.delta0 is not None else [0.0] * n, n, "delta0", positive=False)
        rhs, out = _continuous("esa_gen", a, kk, w, n)
        d0 = x0
        params = (("a", a), ("k", kk), ("omega", w))
    return MESModel(spec.variant, spec.equation, spec.kind, n, params, t_f, x0, d0, rhs=rhs, output=out)


def _continuous(variant: str, a, k, w, n: int) -> Tuple[ca.Function, ca.Function]:
    """``rhs(t, state, J)`` and ``output(t, state)`` of eq. ``mes`` or eq. ``esa_gen``."""
    t = ca.SX.sym("t")
    s = ca.SX.sym("state", n)
    J = ca.SX.sym("J")
    wv, av = ca.DM(w), ca.DM(a)
    if variant == "mes":
        rhs = av * ca.sin(wv * t + math.pi / 2) * J
        out = s + av * ca.sin(wv * t - math.pi / 2)
    else:
        sw = ca.sqrt(wv)
        rhs = av * sw * ca.cos(wv * t) - ca.DM(k) * sw * ca.sin(wv * t) * J
        out = s
    return (ca.Function("mes_rhs", [t, s, J], [rhs], ["t", "state", "J"], ["dstate"]),
            ca.Function("mes_output", [t, s], [out], ["t", "state"], ["delta_hat"]))
