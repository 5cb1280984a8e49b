"""Verification stage: the distributions a robustness campaign draws its samples from.

Each distribution gives a scalar, or a vector when its parameters are arrays
(``Uniform([8, 4], [12, 6])``: two independent entries). A scalar distribution
given for a vector quantity (``"x0"``, ``"delta"``) draws each entry
independently. Sample ``i`` of a campaign draws from its own generator,
``numpy.random.default_rng([seed, i])``, so a sample's values do not depend on
how the samples are split into chunks or which worker runs them.

``Grid`` is not random: the campaign enumerates the Cartesian product of its
grids (in the order the quantities are declared, the last varying fastest) and
sample ``i`` takes grid point ``i mod G``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np

from ...errors import DesignError

__all__ = ["Distribution", "Uniform", "Normal", "TruncatedNormal", "Choice", "Grid", "Fixed", "as_distribution"]


def _array(v, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be a number or a list of numbers, got {v!r}") from None
    if a.ndim > 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise DesignError(f"{what} must be a finite number or a flat list of finite numbers, got {v!r}")
    return a


def _fmt(a: np.ndarray) -> str:
    return f"{float(a):.6g}" if a.ndim == 0 else "[" + ", ".join(f"{float(v):.6g}" for v in a) + "]"


class Distribution:
    """Base class: ``size`` (None: scalar parameters, any size), ``draw(rng, n)`` -> n values."""

    #: the array-valued parameters (their common length is the size)
    _params: Tuple[str, ...] = ()

    def size(self):
        arrays = [np.asarray(getattr(self, k), float) for k in self._params]
        return max(a.size for a in arrays) if any(a.ndim for a in arrays) else None

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover - interface
        raise NotImplementedError

    def _shape(self, n: int):
        s = self.size()
        return (n,) if s is None else (s,)


def _sizes(*arrays) -> Tuple[np.ndarray, ...]:
    sizes = {a.size for a in arrays if a.ndim == 1}
    if len(sizes) > 1:
        raise DesignError(f"distribution parameters have different lengths {sorted(sizes)}")
    return arrays


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on ``[lo, hi]`` (each entry when arrays).

    Parameters
    ----------
    lo : float or sequence of float
        Lower bound (finite; an array for a vector quantity).
    hi : float or sequence of float
        Upper bound, ``>= lo`` entry by entry (of the same length as ``lo`` when both are arrays).

    Raises
    ------
    DesignError
        A bound that is not a finite number or flat list of them, arrays of
        different lengths, or ``hi < lo``.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.Uniform([8, 4], [12, 6]).size(), es.Uniform(1.5, 2.5).describe()
    (2, 'Uniform(1.5, 2.5)')
    """

    lo: object
    hi: object
    _params = ("lo", "hi")

    def __post_init__(self):
        lo, hi = _sizes(_array(self.lo, "Uniform lo"), _array(self.hi, "Uniform hi"))
        if np.any(hi < lo):
            raise DesignError(f"Uniform needs lo <= hi, got lo = {_fmt(lo)}, hi = {_fmt(hi)}")

    def draw(self, rng, n):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        return lo + (hi - lo) * rng.random(self._shape(n))

    def describe(self):
        return f"Uniform({_fmt(np.asarray(self.lo, float))}, {_fmt(np.asarray(self.hi, float))})"


@dataclass(frozen=True)
class Normal(Distribution):
    """Normal with ``mean`` and standard deviation ``std`` (each entry when arrays).

    Parameters
    ----------
    mean : float or sequence of float
        Mean (finite; an array for a vector quantity).
    std : float or sequence of float
        Standard deviation, ``>= 0``.

    Raises
    ------
    DesignError
        A parameter that is not a finite number or flat list of them, arrays
        of different lengths, or a negative ``std``.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.Normal(0.0, 0.01).describe()
    'Normal(0, std 0.01)'
    """

    mean: object
    std: object
    _params = ("mean", "std")

    def __post_init__(self):
        _, std = _sizes(_array(self.mean, "Normal mean"), _array(self.std, "Normal std"))
        if np.any(std < 0):
            raise DesignError(f"Normal std must be >= 0, got {_fmt(std)}")

    def draw(self, rng, n):
        return np.asarray(self.mean, float) + np.asarray(self.std, float) * rng.standard_normal(self._shape(n))

    def describe(self):
        return f"Normal({_fmt(np.asarray(self.mean, float))}, std {_fmt(np.asarray(self.std, float))})"


@dataclass(frozen=True)
class TruncatedNormal(Distribution):
    """Normal(``mean``, ``std``) conditioned on ``[lo, hi]`` (inverse-CDF sampling, exact).

    Parameters
    ----------
    mean : float or sequence of float
        Mean of the normal before truncation.
    std : float or sequence of float
        Its standard deviation, ``> 0``.
    lo : float or sequence of float
        Lower end of the interval.
    hi : float or sequence of float
        Upper end, ``> lo``.

    Raises
    ------
    DesignError
        A parameter that is not a finite number or flat list of them, arrays
        of different lengths, ``std <= 0``, ``hi <= lo``, or an interval that
        holds almost none of the normal's probability (below 1e-12).

    Examples
    --------
    >>> import numpy as np
    >>> import esiac_sym as es
    >>> d = es.TruncatedNormal(1.0, 0.5, 0.0, 2.0)
    >>> d.describe(), bool(np.all((d.draw(np.random.default_rng(0), 100) >= 0.0)))
    ('TruncatedNormal(1, std 0.5, on [0, 2])', True)
    """

    mean: object
    std: object
    lo: object
    hi: object
    _params = ("mean", "std", "lo", "hi")

    def __post_init__(self):
        m, s, lo, hi = _sizes(*(_array(getattr(self, k), f"TruncatedNormal {k}") for k in ("mean", "std", "lo", "hi")))
        if np.any(s <= 0):
            raise DesignError(f"TruncatedNormal std must be > 0, got {_fmt(s)}")
        if np.any(hi <= lo):
            raise DesignError(f"TruncatedNormal needs lo < hi, got lo = {_fmt(lo)}, hi = {_fmt(hi)}")
        from scipy.special import ndtr

        mass = ndtr((hi - m) / s) - ndtr((lo - m) / s)
        if np.any(mass < 1e-12):
            raise DesignError(f"TruncatedNormal: [lo, hi] holds only {float(np.min(mass)):.2g} of the normal's "
                              "probability; move the interval towards the mean")

    def draw(self, rng, n):
        from scipy.special import ndtr, ndtri

        m, s, lo, hi = (np.asarray(getattr(self, k), float) for k in ("mean", "std", "lo", "hi"))
        a, b = ndtr((lo - m) / s), ndtr((hi - m) / s)
        v = m + s * ndtri(a + (b - a) * rng.random(self._shape(n)))
        return np.clip(v, lo, hi)

    def describe(self):
        f = {k: _fmt(np.asarray(getattr(self, k), float)) for k in ("mean", "std", "lo", "hi")}
        return f"TruncatedNormal({f['mean']}, std {f['std']}, on [{f['lo']}, {f['hi']}])"


@dataclass(frozen=True)
class _Listed(Distribution):
    """A list of ``values`` (numbers, or equal-length lists)."""

    values: Sequence

    def __post_init__(self):
        kind = type(self).__name__
        vals = [_array(v, f"{kind} value") for v in self.values] if len(self.values) else []
        if not vals or len({v.shape for v in vals}) != 1:
            raise DesignError(f"{kind} needs a non-empty list of numbers (or of equal-length lists)")

    def size(self):
        v = np.asarray(self.values[0], float)
        return v.size if v.ndim else None

    def describe(self):
        return f"{type(self).__name__}(" + ", ".join(_fmt(np.asarray(v, float)) for v in self.values) + ")"


@dataclass(frozen=True)
class Choice(_Listed):
    """One of ``values`` (numbers, or equal-length lists), each with probability ``1 / len(values)``.

    Parameters
    ----------
    values : sequence
        The values, numbers or equal-length lists of numbers, at least one.

    Raises
    ------
    DesignError
        An empty list, a value that is not finite numbers, or lists of different lengths.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.Choice([1.0, 2.0]).describe()
    'Choice(1, 2)'
    """

    def draw(self, rng, n):
        vals = np.asarray(self.values, float)
        if vals.ndim == 1:
            return vals[rng.integers(0, vals.size, self._shape(n))]
        return vals[int(rng.integers(0, vals.shape[0]))]


@dataclass(frozen=True)
class Grid(_Listed):
    """A grid of ``values`` (numbers, or equal-length lists): not drawn, enumerated (see the module docstring).

    Parameters
    ----------
    values : sequence
        The grid's points, numbers or equal-length lists of numbers, at least one.

    Raises
    ------
    DesignError
        An empty list, a value that is not finite numbers, or lists of different lengths.

    Examples
    --------
    >>> import esiac_sym as es
    >>> g = es.Grid([1.0, 2.0, 3.0])
    >>> g.points, g.at(1, 2).tolist()
    (3, [2.0, 2.0])
    """

    @property
    def points(self) -> int:
        return len(self.values)

    def at(self, j: int, n: int) -> np.ndarray:
        v = np.asarray(self.values[j], float)
        return np.full(n, float(v)) if v.ndim == 0 else v.copy()

    def draw(self, rng, n):  # pragma: no cover - a campaign calls at()
        raise TypeError("a Grid is enumerated by the campaign, not drawn")


@dataclass(frozen=True)
class Fixed(Distribution):
    """A constant (what a plain number in ``vary`` becomes)."""

    value: object
    _params = ("value",)

    def __post_init__(self):
        _array(self.value, "value")

    def draw(self, rng, n):
        v = np.asarray(self.value, float)
        return np.full(n, float(v)) if v.ndim == 0 else v.copy()

    def describe(self):
        return _fmt(np.asarray(self.value, float))


def as_distribution(value, what: str) -> Distribution:
    """``value`` as a :class:`Distribution` (numbers and lists become :class:`Fixed`)."""
    if isinstance(value, Distribution):
        return value
    if isinstance(value, (bool, str)) or value is None:
        raise DesignError(f"{what} must be a distribution (es.Uniform, es.Normal, ...) or a number, got {value!r}")
    try:
        return Fixed(value)
    except DesignError:
        raise DesignError(f"{what} must be a distribution (es.Uniform, es.Normal, ...) or a number, got {value!r}") \
            from None


def grid_size(grids: Sequence[Grid]) -> int:
    return int(math.prod(g.points for g in grids)) if grids else 1
