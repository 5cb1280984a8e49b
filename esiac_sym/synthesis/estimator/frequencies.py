"""Design stage, step 3b (part): the frequency conditions of the MES estimators and default frequencies.

:func:`check_frequencies` holds the lemmas' conditions ``w_i != w_j`` and
``w_i + w_j != w_k`` (``i = j`` included), and for the discrete variants the
same conditions on the sampled frequencies ``w_i t_f mod 2 pi``;
:func:`default_frequencies` gives frequencies that meet them for any number of
parameters and any ``t_f``. :mod:`esiac_sym.synthesis.estimator.mes` re-exports both.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np

from ...errors import DesignError

__all__ = ["check_frequencies", "default_frequencies"]

_TWO_PI = 2.0 * math.pi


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
