"""Design stage, step 1a: samples of the domain and numeric evaluation on them, for the assumption checks.

:class:`LinearizationOptions` (tolerances and sample counts), :func:`sample_domain`
(the deterministic sample points, made in unit coordinates and mapped by
``lo (1 - u) + hi u``), and the helpers of :mod:`esiac_sym.synthesis.lie` and
:mod:`esiac_sym.synthesis.smoothness`: evaluation of CasADi functions on many
samples at once, bisection between samples, bounded local searches, and the
reproducible choice among tied samples.
"""

from __future__ import annotations

import itertools
import numbers
import threading
from dataclasses import dataclass
from typing import Callable, List, Tuple

import casadi as ca
import numpy as np

from ..errors import DesignError, LinearizationError
from ..numbers import fmt_vector

__all__ = ["LinearizationOptions", "sample_domain", "row_norms", "fmt_point", "lie_derivative", "DM_CACHE",
           "eval_nonzeros", "eval_columns", "dense_at", "not_finite_error", "refine_min", "value_and_gradient",
           "first_near_min", "stable_order", "sign_change_point"]

#: Domain narrower than this many units in the last place of its magnitude: refused.
_MIN_ULPS = 16
#: Most counts a LinearizationOptions field may hold (memory: the samples are held at once).
_MAX_COUNT = 1_000_000


@dataclass(frozen=True)
class LinearizationOptions:
    """Tolerances and sampling of the assumption checks (see the module docstring).

    Parameters
    ----------
    zero_tol : float
        Relative tolerance in [0, 1) of the zero tests (identically zero,
        vanishes somewhere, a kink reached).
    rank_tol : float
        Smallest accepted ``sigma_min / sigma_max`` of ``A``, in [0, 1).
    random_points, grid_points, max_corners : int
        Sample counts (0 to 1,000,000 each).
    seed : int
        Seed of the random samples (>= 0).
    refine : bool
        Bisection and local searches between the samples.

    Raises
    ------
    DesignError
        A field of the wrong type or out of range, naming the field.

    Examples
    --------
    >>> import esiac_sym as es
    >>> opts = es.LinearizationOptions(random_points=200, seed=1)
    >>> spec = es.Design(linearization=opts)
    >>> es.LinearizationOptions(zero_tol=2)
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: LinearizationOptions.zero_tol must be a number in [0, 1) (a relative tolerance), got 2
    """

    zero_tol: float = 1e-9
    rank_tol: float = 1e-9
    random_points: int = 1000
    grid_points: int = 4096
    max_corners: int = 1024
    seed: int = 0
    refine: bool = True

    def __post_init__(self) -> None:
        for name in ("zero_tol", "rank_tol"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not 0 <= float(v) < 1:
                raise DesignError(f"LinearizationOptions.{name} must be a number in [0, 1) (a relative tolerance), "
                                  f"got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("random_points", "grid_points", "max_corners", "seed"):
            v = getattr(self, name)
            top = None if name == "seed" else _MAX_COUNT
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral) or v < 0 \
                    or (top is not None and v > top):
                rng = "an int >= 0" if top is None else f"an int from 0 to {top}"
                raise DesignError(f"LinearizationOptions.{name} must be {rng}, got {v!r}")
            object.__setattr__(self, name, int(v))
        if not isinstance(self.refine, (bool, np.bool_)):
            raise DesignError(f"LinearizationOptions.refine must be True or False, got {self.refine!r}")
        object.__setattr__(self, "refine", bool(self.refine))

    def to_dict(self) -> dict:
        return dict(self.__dict__)


# ----------------------------------------------------------------------------------------------- sampling
def sample_domain(lower, upper, options: LinearizationOptions = LinearizationOptions()) -> np.ndarray:
    """Deterministic sample points of the box ``[lower, upper]``, one per column (n x N).

    The centre of the box, its corners (all of them up to n = 10, else
    ``max_corners`` drawn at random), a regular grid (as fine as ``grid_points``
    allows, at least 3 per axis) and ``random_points`` uniform points from
    ``seed``; sorted, without repeats.

    Parameters
    ----------
    lower : sequence of float
        Lower bounds, n finite numbers.
    upper : sequence of float
        Upper bounds, n finite numbers, each above its lower bound.
    options : LinearizationOptions
        Sample counts and seed (default ``LinearizationOptions()``).

    Returns
    -------
    numpy.ndarray
        n x N, the sample points as columns.

    Raises
    ------
    LinearizationError
        A bound not finite, ``lower >= upper``, or a box narrower than the float
        resolution at its magnitude (it cannot be sampled meaningfully).

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.sample_domain([-1.0], [1.0], es.LinearizationOptions(random_points=0, grid_points=3)).tolist()
    [[-1.0, 0.0, 1.0]]
    >>> es.sample_domain([-1, -1], [1, 1]).shape
    (2, 5097)
    """
    lo = np.asarray(lower, dtype=float).ravel()
    up = np.asarray(upper, dtype=float).ravel()
    if lo.shape != up.shape or lo.size == 0:
        raise LinearizationError(f"domain bounds must have the same positive length, got {lo.size} and {up.size}")
    for i in range(lo.size):
        if not (np.isfinite(lo[i]) and np.isfinite(up[i]) and lo[i] < up[i]):
            raise LinearizationError(f"domain of state {i + 1}: [{float(lo[i])!r}, {float(up[i])!r}] is not a finite "
                                     "interval with lower < upper")
        mag = max(abs(lo[i]), abs(up[i]))
        ulp = float(np.ldexp(1.0, max(int(np.frexp(mag)[1]) - 53, -1074)))  # spacing at mag, also at the largest float
        if 0.5 * up[i] - 0.5 * lo[i] < 0.5 * _MIN_ULPS * ulp:
            raise LinearizationError(
                f"domain of state {i + 1}: [{float(lo[i])!r}, {float(up[i])!r}] is narrower than the float resolution "
                f"at its magnitude ({(up[i] - lo[i]) / ulp:.0f} units in the last place of {mag:g}; at least "
                f"{_MIN_ULPS} are needed to sample it)")
    n = lo.size
    rng = np.random.default_rng(options.seed)
    units = [np.full((1, n), 0.5)]
    if n <= 10 and 2 ** n <= options.max_corners:
        units.append(np.array(list(itertools.product((0.0, 1.0), repeat=n))).reshape(-1, n))
    else:
        units.append(rng.integers(0, 2, size=(options.max_corners, n)).astype(float))
    k = int(np.floor(options.grid_points ** (1.0 / n) + 1e-9))
    if k >= 3 or 3 ** n <= 8 * options.grid_points:
        axis = np.linspace(0.0, 1.0, max(k, 3))
        units.append(np.array(list(itertools.product(axis, repeat=n))).reshape(-1, n))
    units.append(rng.random((options.random_points, n)))
    U = np.unique(np.vstack(units), axis=0)  # sorted; the map below is increasing, so X is sorted too
    X = np.clip(lo * (1.0 - U) + up * U, lo, up)
    return X.T


def row_norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row, without overflow for entries near the largest floats (NaN stays NaN)."""
    a = np.abs(np.asarray(a, dtype=float).reshape(len(a), -1))
    top = a.max(axis=1, initial=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return top * np.sqrt(np.sum((a / np.where(top > 0, top, 1.0)[:, None]) ** 2, axis=1))


def _mid(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    return 0.5 * xa + 0.5 * xb  # no overflow near the largest floats


def fmt_point(point) -> str:
    """A point of the domain in messages: ``[0.5, -1, 2]`` (6 significant digits)."""
    return fmt_vector(point, 6, "[]")


# --------------------------------------------------------------------------------------------- evaluation
def lie_derivative(expr: ca.SX, x: ca.SX, field_: ca.SX) -> ca.SX:
    """Lie derivative ``L_field expr = (d expr / dx) field`` (a row per expr entry)."""
    return ca.mtimes(ca.jacobian(expr, x), field_)


DM_CACHE = threading.local()
_CHUNK = 256  # samples per evaluation of a mapped function


def _samples_dm(X: np.ndarray, s: int, e: int) -> ca.DM:
    """Columns ``s:e`` of X as a DM, kept for the two sample sets used last (converting costs more than evaluating)."""
    cache = getattr(DM_CACHE, "entries", None)
    if cache is None:
        cache = DM_CACHE.entries = []
    hit = [k for k, (held, _) in enumerate(cache) if held is X]
    entry = cache.pop(hit[0]) if hit else (X, {})
    cache.insert(0, entry)
    del cache[2:]
    chunks = entry[1]
    width = min(_CHUNK, X.shape[1])
    if (s, e) not in chunks:  # the last chunk padded to the common width with copies of its last column
        cols = np.minimum(np.arange(s, s + width), e - 1)
        chunks[(s, e)] = ca.DM(X[:, cols])
    return chunks[(s, e)]


def eval_nonzeros(fn: ca.Function, X: np.ndarray) -> np.ndarray:
    """The structural nonzeros of ``fn``'s output at each column of X: N x nnz (column-major order)."""
    nnz, N = fn.sparsity_out(0).nnz(), X.shape[1]
    out = np.empty((N, nnz))
    if N == 0 or nnz == 0:
        return out
    width = min(_CHUNK, N)
    mapped = fn.map("map", "serial", width, [], [])  # made once: making a map costs its length
    for s in range(0, N, width):
        e = min(s + width, N)
        res = mapped(_samples_dm(X, s, e))
        out[s:e] = np.array(res.nonzeros(), dtype=float).reshape(width, nnz)[:e - s]
    return out


def eval_columns(fn: ca.Function, X: np.ndarray) -> np.ndarray:
    """Evaluate an x -> matrix function at each column of X; returns N x numel (column-major per sample)."""
    sp = fn.sparsity_out(0)
    out = np.zeros((X.shape[1], sp.numel()))
    out[:, np.array(sp.find(), dtype=int)] = eval_nonzeros(fn, X)
    return out


def dense_at(fn: ca.Function) -> Callable[[np.ndarray], np.ndarray]:
    """``z -> fn(z)`` as a dense numpy array."""
    sp = fn.sparsity_out(0)
    idx = np.array(sp.find(), dtype=int)

    def at(z):
        out = np.zeros(sp.numel())
        out[idx] = np.array(fn(z).nonzeros(), dtype=float)
        return out.reshape(sp.size1(), sp.size2(), order="F")
    return at


def not_finite_error(what: str, value, point) -> LinearizationError:
    return LinearizationError(f"{what} is not finite ({float(value)!r}) at x={fmt_point(point)}: it must be "
                              "defined on all of the domain (Assumption 1; restrict the domain or fix the expression)")


def _spg(objective, x0: np.ndarray, lo: np.ndarray, up: np.ndarray, maxiter: int, ftol: float,
         gtol: float) -> Tuple[float, np.ndarray]:
    """Spectral projected gradient on the box ``[lo, up]`` (Birgin, Martinez and Raydan 2000, SPG2).

    Barzilai-Borwein steps along the projected gradient, a nonmonotone Armijo line search (memory 10) with
    safeguarded quadratic backtracking. Stops when the projected gradient step is below ``gtol`` (absolute,
    infinity norm, in the box's unit scale), the value changes by less than ``ftol`` relative, or after
    ``maxiter`` iterations. Non-finite values are rejected by the line search.
    """
    width = np.where(up > lo, up - lo, 1.0)

    def proj(z):
        return np.minimum(np.maximum(z, lo), up)

    x = proj(np.asarray(x0, dtype=float))
    f, g = objective(x)
    if not np.isfinite(f) or not np.all(np.isfinite(g)):
        return np.inf, x
    best_f, best_x = f, x
    d = proj(x - g) - x
    alpha = 1.0 / max(float(np.max(np.abs(d / width))), 1e-30)
    alpha = min(max(alpha, 1e-30), 1e30)
    hist = [f]
    for _ in range(maxiter):
        d = proj(x - alpha * g) - x
        if float(np.max(np.abs(d / width))) <= gtol:
            break
        gd = float(g @ d)
        if not gd < 0:
            break
        fmax, lam = max(hist), 1.0
        while True:
            xn = x + lam * d
            fn, gn = objective(xn)
            if np.isfinite(fn) and np.all(np.isfinite(gn)) and fn <= fmax + 1e-4 * lam * gd:
                break
            if np.isfinite(fn):
                den = fn - f - lam * gd
                lt = -0.5 * lam * lam * gd / den if den > 0 else 0.5 * lam
                lam = lt if 0.1 * lam <= lt <= 0.9 * lam else 0.5 * lam
            else:
                lam *= 0.5
            if lam < 1e-20:
                return best_f, best_x
        s_, y_ = xn - x, gn - g
        sy = float(s_ @ y_)
        alpha = min(max(float(s_ @ s_) / sy, 1e-30), 1e30) if sy > 0 else 1e30
        f_old = f
        x, f, g = xn, fn, gn
        if f < best_f:
            best_f, best_x = f, x
        hist = (hist + [f])[-10:]
        if abs(f_old - f) <= ftol * max(abs(f), abs(f_old), 1e-300):
            break
    return best_f, best_x


def refine_min(objective, starts: List[np.ndarray], lo, up, iters: int = 200,
                polish_below: float = 1e-6) -> Tuple[float, np.ndarray]:
    """Bounded local minimization of ``objective`` (``z -> (value, gradient)``) from each start; best value and point.

    A quick pass (:func:`_spg`, 50 iterations, default tolerances) from every
    start; the best result is polished with tolerances at the floating-point
    floor only when it came below ``polish_below`` (a candidate zero), which
    keeps the common case (a function far from zero) cheap. Non-finite values
    count as no result. (NumPy only: importing SciPy's optimizers was half of
    a design's time.)
    """
    lo, up = np.asarray(lo, dtype=float), np.asarray(up, dtype=float)

    def run(x0, maxiter, ftol, gtol):
        try:
            with np.errstate(all="ignore"):
                v, xv = _spg(objective, x0, lo, up, maxiter, ftol, gtol)
            return float(v), np.clip(np.asarray(xv, dtype=float), lo, up)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return np.inf, x0

    best_v, best_x = np.inf, starts[0]
    for x0 in starts:
        v, xv = run(x0, 50, 1e-9, 1e-8)
        if np.isfinite(v) and v < best_v:
            best_v, best_x = v, xv
    if best_v < polish_below:
        v, xv = run(best_x, iters, 0.0, 0.0)
        if np.isfinite(v) and v < best_v:
            best_v, best_x = v, xv
    return best_v, best_x


def value_and_gradient(expr: ca.SX, x: ca.SX, sign: float = 1.0):
    """``z -> (sign * expr(z), sign * grad expr(z))`` for a scalar expression, as :func:`refine_min` takes it."""
    fn = ca.Function("vg", [x], [expr, ca.gradient(expr, x)])

    def vg(z):
        v, g = fn(z)
        return sign * float(v), sign * np.array(g, dtype=float).ravel()
    return vg


def first_near_min(values: np.ndarray, rtol: float = 1e-9) -> int:
    """Index of the first value within ``rtol`` of the smallest: the sample reported is the same on every machine.

    Samples that tie mathematically (the manipulator's condition number does not
    depend on ``q1``) differ in their last bits between CPUs and BLAS builds;
    a plain ``argmin`` would report a different one on each.
    """
    v = np.asarray(values, dtype=float)
    vmin = float(np.min(v))
    return int(np.flatnonzero(v <= vmin + rtol * abs(vmin))[0])


def stable_order(values: np.ndarray, digits: int = 9) -> np.ndarray:
    """``argsort`` of ``values`` rounded to ``digits`` significant digits, ties kept in sample order."""
    v = np.asarray(values, dtype=float)
    with np.errstate(all="ignore"):
        mag = np.where(np.isfinite(v) & (v != 0), 10.0 ** np.floor(np.log10(np.abs(v))), 1.0)
        rounded = np.where(np.isfinite(v), np.round(v / mag, digits - 1) * mag, v)
    return np.argsort(rounded, kind="stable")


def _bisect_sign_change(fn_scalar, xa: np.ndarray, xb: np.ndarray, iters: int = 80) -> np.ndarray:
    """A point on the segment [xa, xb] where the continuous ``fn_scalar`` changes sign."""
    fa = fn_scalar(xa)
    for _ in range(iters):
        xm = _mid(xa, xb)
        fm = fn_scalar(xm)
        if fm == 0 or not np.isfinite(fm):
            return xm
        if np.sign(fm) == np.sign(fa):
            xa, fa = xm, fm
        else:
            xb = xm
    return _mid(xa, xb)


def sign_change_point(values: np.ndarray, X: np.ndarray, fn_scalar):
    """If the sampled scalar ``values`` take both signs, a zero on a segment between samples (else None).

    The box is connected, so a continuous function that is positive at one
    sample and negative at another vanishes somewhere in between.
    """
    neg, pos = np.flatnonzero(values < 0), np.flatnonzero(values > 0)
    if neg.size == 0 or pos.size == 0:
        return None
    j = int(neg[np.argmax(values[neg])])  # the negative sample closest to zero
    scale = np.maximum(np.abs(X).max(axis=1, keepdims=True), np.finfo(float).tiny)
    d = np.linalg.norm(X[:, pos] / scale - X[:, [j]] / scale, axis=0)
    k = int(pos[np.argmin(d)])
    return _bisect_sign_change(fn_scalar, X[:, j].copy(), X[:, k].copy())
