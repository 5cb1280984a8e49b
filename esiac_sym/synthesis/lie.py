"""Design stage, step 1: input-output linearization by Lie derivatives (eqs. ``linear``, ``linear_c``).

For each output ``h_i`` the relative degree ``r_i`` is the smallest ``k + 1``
with ``L_g L_f^k h_i`` not identically zero. The paper's Assumption 2 needs
it *well defined at every point of X*; Sec. 3 needs the decoupling matrix
``A[i, j] = L_{g_j} L_f^{r_i - 1} h_i`` nonsingular on X and ``sum r_i = n``;
Assumption 1 needs ``f``, ``g`` and ``h`` smooth (C-infinity) on X.

How the assumptions are decided (the numbers are :class:`LinearizationOptions`):

* "defined and smooth on X" (Assumption 1): ``f``, ``g``, ``h`` (for a
  mechanical form ``f0``, ``gB``, ``M``, ``fM`` and ``h``) are finite at every
  sample. Their expression graphs are searched for operations that are not
  smooth everywhere (``fabs``, ``sign``, ``floor``, ``ceil``, ``fmin``,
  ``fmax``, ``copysign``, ``fmod``, ``remainder``, ``hypot``, ``atan2``,
  comparisons and logical operations, ``if_else``) or not defined everywhere
  (division, ``log``, ``sqrt``, fractional powers, ``asin``, ``acos``,
  ``atanh``, ``acosh``, ``log1p``, ``tan``...); for each, the quantity whose
  value decides it (the argument of ``fabs``, the difference of the two
  arguments of ``fmin`` or of a comparison, a denominator...) is sampled, its
  range extended by a bounded local search, and the design is refused when
  the kink, jump or singularity is reached on X (touching it counts: ``fabs``
  of an argument that reaches 0, a denominator that reaches 0; a comparison
  counts when it changes value). Accepted non-smooth operations are listed in
  the summary with the reason ("its argument keeps its sign").
* "identically zero": the expression is structurally zero (after CasADi's
  simplification where the expression is small enough, see below), or, at
  every sample, ``|L_g L_f^k h_i| <= zero_tol |grad L_f^k h_i| |g|_F``. By
  Cauchy-Schwarz the ratio is at most 1: it is the cosine of the angle between
  the gradient and the columns of ``g``, so the rule is relative and scaling
  ``h``, ``g`` or ``u`` changes nothing. What remains of a cancellation
  (``g = [sin(2 x) - 2 sin x cos x, 1]``: 1e-16 against ``|g| = 1``) is zero; a
  small but genuine input gain (``g = [0, 1e-10]``: 1e-10 against
  ``|g| = 1e-10``) is not. The chain itself is checked the same way: an
  ``L_f^{k+1} h_i`` below ``zero_tol |grad L_f^k h_i| |f|`` at every sample
  (round-off of a cancellation in ``f``) means the input never reaches the
  output, and is refused;
* "vanishes somewhere": the smallest sampled norm is below ``zero_tol`` times
  the largest, or (single input) the expression changes sign between two
  samples and bisection finds the zero, or a bounded local minimization of
  ``||L_g L_f^k h_i||^2`` started from the five smallest samples reaches that
  level;
* "A singular somewhere": the inverse condition number ``sigma_min / sigma_max``
  of ``A`` (relative by construction) is below ``rank_tol`` at a sample, at a
  zero of ``det A`` located by bisection between two samples where it has
  opposite signs (p = m; the box is connected, so such a zero exists), or at
  the minimum of the Hadamard ratio ``det(A A') / prod_i |a_i|^2`` found by a
  bounded local search (exact gradient) from the three worst samples.
* finiteness: the Lie derivatives tested, the normal-form coordinates ``xi``,
  ``b`` and ``A`` are finite at every sample; the message names the quantity
  and the point.

Samples: the centre of the box, its corners (all of them up to n = 10, else
1024 drawn at random), a regular grid (as fine as ``grid_points`` allows, at
least 3 per axis) and ``random_points`` uniform points from a fixed seed, so
the decision is deterministic. They are made in unit coordinates ``u`` and
mapped by ``lo (1 - u) + hi u`` (no overflow near the largest floats, exact
at the corners, clipped into the box); a box narrower than 16 units in the
last place of its magnitude cannot be sampled and is refused.

Size: CasADi's ``simplify`` costs the square of the expression's size. An
expression above ``SIMPLIFY_MAX_INSTRUCTIONS`` instructions, or past a total
budget of ``SIMPLIFY_BUDGET`` (sum of squared sizes), is used as it is; the
summary says how many. No decision depends on simplification: every zero
test is also numeric. Progress is logged at INFO (``esiac-design -v``).
"""

from __future__ import annotations

import itertools
import logging
import numbers
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Tuple

import casadi as ca
import numpy as np

from ..artifacts import round_sig
from ..errors import DesignError, LinearizationError
from ..model.system import System

__all__ = ["Linearization", "MechanicalDecoupling", "LinearizationOptions", "AssumptionChecks", "linearize", "sample_domain",
           "SIMPLIFY_MAX_INSTRUCTIONS", "SIMPLIFY_BUDGET"]

_log = logging.getLogger(__name__)

#: Largest expression (CasADi instructions) given to ``ca.simplify`` (about 0.3 s at this size).
SIMPLIFY_MAX_INSTRUCTIONS = 10_000
#: Total simplification work per linearization, as the sum of squared expression sizes (some 10 s).
SIMPLIFY_BUDGET = 3e9
#: Domain narrower than this many units in the last place of its magnitude: refused.
_MIN_ULPS = 16
#: Most counts a LinearizationOptions field may hold (memory: the samples are held at once).
_MAX_COUNT = 1_000_000
#: Most local searches between the samples of the smoothness check (the kinks nearest their sampled range first).
_MAX_SEARCHES = 32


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


@dataclass(frozen=True)
class AssumptionChecks:
    """What was checked on the domain and what was found.

    ``smoothness`` states each non-smooth operation of ``f``, ``g``, ``h`` and
    why it is smooth on X; ``notes`` says what was bounded (simplification
    skipped for large expressions). Both enter :meth:`to_dict` only when not
    empty, so the record of a smooth, small model is as it was.
    """

    n_samples: int
    zero_tests: Tuple[Tuple[str, ...], ...]
    min_sigma: float
    worst_condition: float
    worst_condition_point: Tuple[float, ...]
    options: LinearizationOptions
    extra: Tuple[Tuple[str, float], ...] = ()
    smoothness: Tuple[str, ...] = ()
    notes: Tuple[str, ...] = ()

    def to_dict(self) -> dict:
        out = {
            **round_sig(dict(self.extra)),
            "n_samples": self.n_samples,
            "relative_degree_tests": [list(t) for t in self.zero_tests],
            "decoupling_min_singular_value": round_sig(self.min_sigma),
            "decoupling_worst_condition_number": round_sig(self.worst_condition),
            "decoupling_worst_condition_point": round_sig(list(self.worst_condition_point)),
            "options": self.options.to_dict(),
        }
        if self.smoothness:
            out["smoothness"] = list(self.smoothness)
        if self.notes:
            out["notes"] = list(self.notes)
        return out


@dataclass(frozen=True)
class MechanicalDecoupling:
    """``A = Abar M^{-1}`` and ``b = c + Abar M^{-1} fM`` for a system with a mechanical form."""

    Abar: ca.SX
    c: ca.SX
    M: ca.SX
    fM: ca.SX
    apply: Any = None  # w -> M w - fM (the form's inverse dynamics, or the product)


@dataclass(frozen=True)
class Linearization:
    """Result of :func:`linearize`.

    Attributes
    ----------
    relative_degree : tuple of int
        The vector relative degree ``(r_1, ..., r_m)``.
    A : casadi.Function
        ``x -> m x p`` decoupling matrix, ``A[i, j] = L_{g_j} L_f^{r_i-1} h_i``.
    b : casadi.Function
        ``x -> m``, ``b[i] = L_f^{r_i} h_i``.
    xi : casadi.Function
        ``x -> sum(r_i)``, the normal-form coordinates
        ``[h_1, L_f h_1, ..., L_f^{r_1-1} h_1, h_2, ..., L_f^{r_m-1} h_m]``.
    internal_dynamics_dim : int
        ``n - sum(r_i)``; nonzero only with ``allow_internal_dynamics=True``.
    lie : tuple of tuple of casadi.SX
        ``lie[i][k] = L_f^k h_i`` for ``k = 0 .. r_i`` (symbolic, in ``system.x``).
    A_expr, b_expr, xi_expr : casadi.SX
        The symbolic expressions behind the three functions.
    checks : AssumptionChecks
        How the assumptions were decided.
    mechanical : MechanicalDecoupling or None
        The factors of ``A`` and ``b`` when the system has a mechanical form:
        the controller then applies ``A^{-1} = M Abar^{-1}`` without inverting ``M``.
    """

    system: System
    relative_degree: Tuple[int, ...]
    A: ca.Function
    b: ca.Function
    xi: ca.Function
    internal_dynamics_dim: int
    lie: Tuple[Tuple[ca.SX, ...], ...] = field(repr=False)
    A_expr: ca.SX = field(repr=False)
    b_expr: ca.SX = field(repr=False)
    xi_expr: ca.SX = field(repr=False)
    checks: AssumptionChecks = field(repr=False)
    mechanical: Optional[MechanicalDecoupling] = field(default=None, repr=False)

    @property
    def internal_dynamics(self) -> int:
        """Alias of ``internal_dynamics_dim``."""
        return self.internal_dynamics_dim

    def to_dict(self) -> dict:
        return {
            "relative_degree": list(self.relative_degree),
            "internal_dynamics_dim": self.internal_dynamics_dim,
            "linearizable": self.internal_dynamics_dim == 0,
            "checks": self.checks.to_dict(),
        }


# ----------------------------------------------------------------------------------------------- sampling
def sample_domain(lower, upper, options: LinearizationOptions = LinearizationOptions()) -> np.ndarray:
    """Deterministic sample points of the box ``[lower, upper]``, one per column (n x N).

    Raises
    ------
    LinearizationError
        A bound not finite, ``lower >= upper``, or a box narrower than the float
        resolution at its magnitude (it cannot be sampled meaningfully).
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


def _rownorm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row, without overflow for entries near the largest floats (NaN stays NaN)."""
    a = np.abs(np.asarray(a, dtype=float).reshape(len(a), -1))
    top = a.max(axis=1, initial=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return top * np.sqrt(np.sum((a / np.where(top > 0, top, 1.0)[:, None]) ** 2, axis=1))


def _mid(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    return 0.5 * xa + 0.5 * xb  # no overflow near the largest floats


def _fmt(point) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in point) + "]"


# --------------------------------------------------------------------------------------------- evaluation
def _lie(expr: ca.SX, x: ca.SX, field_: ca.SX) -> ca.SX:
    """Lie derivative ``L_field expr = (d expr / dx) field`` (a row per expr entry)."""
    return ca.mtimes(ca.jacobian(expr, x), field_)


_DM = threading.local()
_CHUNK = 256  # samples per evaluation of a mapped function


def _samples_dm(X: np.ndarray, s: int, e: int) -> ca.DM:
    """Columns ``s:e`` of X as a DM, kept for the two sample sets used last (converting costs more than evaluating)."""
    cache = getattr(_DM, "entries", None)
    if cache is None:
        cache = _DM.entries = []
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


def _eval_nz(fn: ca.Function, X: np.ndarray) -> np.ndarray:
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


def _eval_columns(fn: ca.Function, X: np.ndarray) -> np.ndarray:
    """Evaluate an x -> matrix function at each column of X; returns N x numel (column-major per sample)."""
    sp = fn.sparsity_out(0)
    out = np.zeros((X.shape[1], sp.numel()))
    out[:, np.array(sp.find(), dtype=int)] = _eval_nz(fn, X)
    return out


def _dense_at(fn: ca.Function) -> Callable[[np.ndarray], np.ndarray]:
    """``z -> fn(z)`` as a dense numpy array."""
    sp = fn.sparsity_out(0)
    idx = np.array(sp.find(), dtype=int)

    def at(z):
        out = np.zeros(sp.numel())
        out[idx] = np.array(fn(z).nonzeros(), dtype=float)
        return out.reshape(sp.size1(), sp.size2(), order="F")
    return at


def _not_finite(what: str, value, point) -> LinearizationError:
    return LinearizationError(f"{what} is not finite ({float(value)!r}) at x={_fmt(point)}: it must be defined on all "
                              "of the domain (Assumption 1; restrict the domain or fix the expression)")


def _refine_min(objective, starts: List[np.ndarray], lo, up, iters: int = 200,
                polish_below: float = 1e-6) -> Tuple[float, np.ndarray]:
    """Bounded local minimization of ``objective`` (``z -> (value, gradient)``) from each start; best value and point.

    A quick L-BFGS-B pass with default tolerances from every start; the best
    result is polished with tolerances at the floating-point floor only when it
    came below ``polish_below`` (a candidate zero), which keeps the common case
    (a function far from zero) cheap. Non-finite values count as no result.
    """
    from scipy.optimize import minimize

    bounds = list(zip(lo, up))

    def run(x0, opts):
        try:
            with np.errstate(all="ignore"):
                res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds, options=opts)
            return float(res.fun), np.clip(np.asarray(res.x, dtype=float), lo, up)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return np.inf, x0

    best_v, best_x = np.inf, starts[0]
    for x0 in starts:
        v, xv = run(x0, {"maxiter": 50})
        if np.isfinite(v) and v < best_v:
            best_v, best_x = v, xv
    if best_v < polish_below:
        v, xv = run(best_x, {"maxiter": iters, "ftol": 1e-300, "gtol": 1e-300})
        if np.isfinite(v) and v < best_v:
            best_v, best_x = v, xv
    return best_v, best_x


def _value_and_gradient(expr: ca.SX, x: ca.SX, sign: float = 1.0):
    """``z -> (sign * expr(z), sign * grad expr(z))`` for a scalar expression, as :func:`_refine_min` takes it."""
    fn = ca.Function("vg", [x], [expr, ca.gradient(expr, x)])

    def vg(z):
        v, g = fn(z)
        return sign * float(v), sign * np.array(g, dtype=float).ravel()
    return vg


def _first_near_min(values: np.ndarray, rtol: float = 1e-9) -> int:
    """Index of the first value within ``rtol`` of the smallest: the sample reported is the same on every machine.

    Samples that tie mathematically (the manipulator's condition number does not
    depend on ``q1``) differ in their last bits between CPUs and BLAS builds;
    a plain ``argmin`` would report a different one on each.
    """
    v = np.asarray(values, dtype=float)
    vmin = float(np.min(v))
    return int(np.flatnonzero(v <= vmin + rtol * abs(vmin))[0])


def _stable_order(values: np.ndarray, digits: int = 9) -> np.ndarray:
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


def _sign_change_point(values: np.ndarray, X: np.ndarray, fn_scalar):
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


class _Simplifier:
    """``ca.simplify`` within a size bound and a total budget; counts what it left as it was."""

    def __init__(self, x: ca.SX):
        self.x, self.spent, self.skipped, self.largest = x, 0.0, 0, 0

    def __call__(self, expr: ca.SX) -> ca.SX:
        if expr.nnz() == 0 or expr.is_constant():
            return expr
        size = ca.Function("size", [self.x], [expr]).n_instructions()
        if size > SIMPLIFY_MAX_INSTRUCTIONS or self.spent + float(size) ** 2 > SIMPLIFY_BUDGET:
            self.skipped += 1
            self.largest = max(self.largest, size)
            _log.info("expression of %d instructions used unsimplified (bound %d, budget %.2g)", size,
                      SIMPLIFY_MAX_INSTRUCTIONS, SIMPLIFY_BUDGET)
            return expr
        self.spent += float(size) ** 2
        return ca.simplify(expr)

    def notes(self) -> Tuple[str, ...]:
        if not self.skipped:
            return ()
        return (f"CasADi simplification skipped for {self.skipped} expression(s) (largest {self.largest} instructions; "
                f"bound {SIMPLIFY_MAX_INSTRUCTIONS} instructions, budget {SIMPLIFY_BUDGET:.3g} squared instructions); "
                "their zero tests are numeric",)


# ------------------------------------------------------------------------------ smoothness (Assumption 1)
# rules: when the decisive quantity s, sampled over [lo, hi] (tolerance t), reaches the kink
_ZERO, _POS, _LT, _LE, _EQ, _FLOOR, _CEIL, _TRUNC, _ROUND = range(9)
_NAMES = {ca.OP_FABS: "fabs", ca.OP_SIGN: "sign", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_COPYSIGN: "copysign",
          ca.OP_HYPOT: "hypot", ca.OP_ATAN2: "atan2", ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!=",
          ca.OP_NOT: "!", ca.OP_AND: "&&", ca.OP_OR: "||", ca.OP_IF_ELSE_ZERO: "if_else", ca.OP_FLOOR: "floor",
          ca.OP_CEIL: "ceil", ca.OP_FMOD: "fmod", ca.OP_REMAINDER: "remainder"}
_SINGULAR = {ca.OP_DIV: "division", ca.OP_INV: "1/x", ca.OP_LOG: "log", ca.OP_SQRT: "sqrt", ca.OP_POW: "pow",
             ca.OP_CONSTPOW: "pow", ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATANH: "atanh", ca.OP_ERFINV: "erfinv",
             ca.OP_ACOSH: "acosh", ca.OP_LOG1P: "log1p", ca.OP_TAN: "tan"}
_BOOLEAN = (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND, ca.OP_OR)


@dataclass
class _Kink:
    node: Any          # the SX node of the operation
    s: ca.SX           # the quantity that decides it
    rule: int
    bad: str           # the reason, when reached
    good: str          # the reason, when not
    singular: bool = False
    quiet: bool = False  # not listed in the summary when accepted


def _kinks_of(node) -> List[_Kink]:
    """The decisive quantities of one operation (empty when it is smooth everywhere or they are constants)."""
    return [kk for kk in _all_kinks_of(node) if not kk.s.is_constant()]


def _all_kinks_of(node) -> List[_Kink]:
    op = node.op()
    d = [node.dep(j) for j in range(node.n_dep())]

    def K(s, rule, bad, good, **kw):
        return _Kink(node, s, rule, bad, good, **kw)

    def S(s, rule, bad):  # a singularity: refused when reached, not listed when not
        return _Kink(node, s, rule, bad, "", singular=True, quiet=True)
    if op in (ca.OP_FABS, ca.OP_SIGN):
        return [K(d[0], _ZERO, "its argument {sign}", "its argument keeps its sign ({rng})")]
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        return [K(d[0] - d[1], _ZERO, "its two arguments {cross}", "its two arguments do not cross (difference {rng})")]
    if op == ca.OP_COPYSIGN:
        return [K(d[0], _ZERO, "its first argument {sign}", "its first argument keeps its sign ({rng})"),
                K(d[1], _ZERO, "its second argument {sign}", "its second argument keeps its sign ({rng})")]
    if op == ca.OP_HYPOT:
        return [K(node, _POS, "both arguments vanish", "its arguments never vanish together (hypot {rng})")]
    if op == ca.OP_ATAN2:
        return [K(ca.hypot(d[0], d[1]) + d[1], _POS, "it reaches its branch cut (y = 0, x <= 0)",
                  "it stays off its branch cut (y = 0, x <= 0)")]
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        rule = {ca.OP_LT: _LT, ca.OP_LE: _LE}.get(op, _EQ)
        return [K(d[0] - d[1], rule, "it changes value",
                  "its value is constant, its two sides do not cross (difference {rng})")]
    if op in (ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_IF_ELSE_ZERO):
        conds = d[:1] if op == ca.OP_IF_ELSE_ZERO else d
        return [K(c, _EQ, "its condition changes value", "its condition is constant ({rng})", quiet=c.op() in _BOOLEAN)
                for c in conds if not c.is_constant()]
    if op in (ca.OP_FLOOR, ca.OP_CEIL):
        return [K(d[0], _FLOOR if op == ca.OP_FLOOR else _CEIL, "its argument crosses the integer {c:g}",
                  "its value is constant, its argument crosses no integer ({rng})")]
    if op in (ca.OP_FMOD, ca.OP_REMAINDER):
        q, what = (_TRUNC, "integer") if op == ca.OP_FMOD else (_ROUND, "half-integer")
        return [K(d[0] / d[1], q, f"the quotient of its arguments crosses the {what} {{c:g}}",
                  f"the quotient of its arguments crosses no {what} ({{rng}})"),
                K(d[1], _ZERO, "its divisor {sign}", "", singular=True, quiet=True)]
    if op in (ca.OP_DIV, ca.OP_INV):
        return [S(d[-1], _ZERO, "its denominator {sign}")]
    if op in (ca.OP_LOG, ca.OP_SQRT):
        return [S(d[0], _POS, "its argument reaches 0 or below")]
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        e = float(d[1]) if d[1].is_constant() else None
        if e is not None and e == round(e):
            return [] if e >= 0 else [S(d[0], _ZERO, "its base {sign} (negative power)")]
        return [S(d[0], _POS, "its base reaches 0 or below (fractional or variable power)")]
    if op in (ca.OP_ASIN, ca.OP_ACOS, ca.OP_ATANH, ca.OP_ERFINV):
        return [S(1 - d[0] * d[0], _POS, "its argument reaches |.| >= 1")]
    if op == ca.OP_ACOSH:
        return [S(d[0] - 1, _POS, "its argument reaches 1 or below")]
    if op == ca.OP_LOG1P:
        return [S(d[0] + 1, _POS, "its argument reaches -1 or below")]
    if op == ca.OP_TAN:
        return [S(ca.cos(d[0]), _ZERO, "its argument reaches an odd multiple of pi/2")]
    return []


def _reached(rule: int, lo: float, hi: float, t: float) -> Optional[float]:
    """The kink value reached by a quantity ranging over [lo, hi] (tolerance t), or None."""
    if rule == _ZERO:
        return 0.0 if lo <= t and hi >= -t else None
    if rule == _POS:
        return 0.0 if lo <= t else None
    if rule == _LT:
        return 0.0 if lo < 0 <= hi else None
    if rule == _LE:
        return 0.0 if lo <= 0 < hi else None
    if rule == _EQ:
        return 0.0 if lo <= 0 <= hi and not lo == hi == 0 else None
    step = {_FLOOR: np.floor, _CEIL: np.ceil, _TRUNC: np.trunc, _ROUND: np.rint}[rule]
    if step(lo) == step(hi):
        return None
    if rule == _FLOOR:
        return float(np.floor(lo) + 1)
    if rule == _CEIL:
        return float(np.ceil(lo)) + 0.0  # not -0
    if rule == _TRUNC:  # trunc steps at every nonzero integer
        return float(np.ceil(lo)) or 1.0
    return float(np.floor(lo + 0.5) + 0.5)


def _gap(rule: int, lo: float, hi: float) -> float:
    """Distance of the nearest kink from the sampled range [lo, hi], relative to its width (inf: constant)."""
    width = hi - lo
    if not width > 0:
        return np.inf
    if rule in (_ZERO, _POS, _LT, _LE, _EQ):
        gap = lo if lo > 0 else -hi
    else:  # steps at the integers (half-integers for remainder)
        off = 0.5 if rule == _ROUND else 0.0
        gap = min((lo - off) - np.floor(lo - off), np.ceil(hi - off) - (hi - off))
    return gap / width


def _describe(node, x: ca.SX, names: Tuple[str, ...], limit: int = 60) -> str:
    """The operation as the user wrote it, states by name (``fabs(x1-0.5)``), or ``fabs(...)`` when long."""
    op = node.op()
    name = _NAMES.get(op) or _SINGULAR.get(op, "operation")
    try:
        shown = str(ca.substitute(node, x, ca.vertcat(*[ca.SX.sym(nm) for nm in names])))
    except RuntimeError:
        shown = ""
    if not shown or "@" in shown or len(shown) > limit:
        return f"{name}(...)" if name[0].isalpha() else f"a comparison '{name}'"
    return shown


def _parts(system: System):
    """(name, expression, row names, column names) of the user's expressions."""
    s, F = system, system.form
    xs, us, ys = s.state_names, s.input_names, s.output_names
    if F is None:
        return [("f", s.f, ("state", xs), None), ("g", s.g, ("state", xs), ("input", us)),
                ("h", s.h, ("output", ys), None)]
    return [("form.f0", F.f0, ("state", xs), None), ("form.gB", F.gB, ("state", xs), ("input", us)),
            ("form.M", F.M, ("input", us), ("input", us)), ("form.fM", F.fM, ("input", us), None),
            ("h", s.h, ("output", ys), None)]


def _entry(name: str, expr: ca.SX, rows, cols, k: int) -> str:
    """``g row 2, column 1 (state x2, input u1)`` for the k-th structural nonzero of ``expr``."""
    r, c = expr.sparsity().get_triplet()
    i, j = r[k], c[k]
    if cols is None:
        return f"{name} row {i + 1} ({rows[0]} {rows[1][i]})"
    return f"{name} row {i + 1}, column {j + 1} ({rows[0]} {rows[1][i]}, {cols[0]} {cols[1][j]})"


def _scan(expr: ca.SX, x: ca.SX, ops) -> list:
    """The SX nodes of ``expr`` whose operation is in ``ops``, in evaluation order."""
    fn = ca.Function("scan", [x], [ca.vec(expr)])
    ids = [fn.instruction_id(k) for k in range(fn.n_instructions())]
    hits = [k for k, op in enumerate(ids) if op in ops]
    if not hits:
        return []
    nodes = fn.instructions_sx()
    return [nodes[k] for k in hits]


def _where(node, part, x: ca.SX) -> str:
    """The first entry of ``part`` whose expression holds ``node``."""
    name, expr, rows, cols = part
    key = node.element_hash()
    for k in range(expr.nnz()):
        if any(nd.element_hash() == key for nd in _scan(expr.nz[k], x, (node.op(),))):
            return _entry(name, expr, rows, cols, k)
    return name


def _check_smoothness(system: System, X: np.ndarray, opts: LinearizationOptions) -> Tuple[str, ...]:
    """Refuse a kink, jump or singularity of f, g, h reached on X; the statements for those that are not."""
    x, lo, up = system.x, np.array(system.domain[0]), np.array(system.domain[1])
    ops = set(_NAMES) | set(_SINGULAR)
    seen, kinks = set(), []
    for part in _parts(system):
        for node in _scan(part[1], x, ops):
            if node.element_hash() not in seen:
                seen.add(node.element_hash())
                kinks += [(kk, part) for kk in _kinks_of(node)]
    if not kinks:
        return ()
    _log.info("smoothness: %d operation(s) of f, g, h to check on the domain", len(kinks))
    S = _eval_nz(ca.Function("kinks", [x], [ca.vertcat(*[kk.s for kk, _ in kinks])]), X)
    ranges = []
    for j, (kk, _) in enumerate(kinks):
        ok = np.isfinite(S[:, j])
        lo_s, hi_s = (float(S[ok, j].min()), float(S[ok, j].max())) if np.any(ok) else (np.nan, np.nan)
        open_ = np.any(ok) and _reached(kk.rule, lo_s, hi_s, opts.zero_tol * max(abs(lo_s), abs(hi_s))) is None
        ranges.append((lo_s, hi_s, _gap(kk.rule, lo_s, hi_s) if open_ else np.inf))
    # local searches between the samples for the kinks nearest the sampled ranges (at most _MAX_SEARCHES)
    gaps = np.array([r[2] for r in ranges])
    search = set(int(j) for j in np.argsort(gaps, kind="stable")[:_MAX_SEARCHES] if gaps[j] < 1) if opts.refine else set()
    states, out = system.state_names, []
    for j, (kk, part) in enumerate(kinks):
        vals = S[:, j]
        ok = np.isfinite(vals)
        if not np.any(ok):
            continue
        s_lo, s_hi = ranges[j][:2]
        t = opts.zero_tol * max(abs(s_lo), abs(s_hi))
        extra = []  # (value, point) found by the local searches
        if j in search:
            for sign in ((1.0,) if kk.rule == _POS else (1.0, -1.0)):
                starts = [X[:, c] for c in _stable_order(sign * np.where(ok, vals, np.inf))[:3]]
                v, xv = _refine_min(_value_and_gradient(kk.s, x, sign), starts, lo, up, polish_below=-np.inf)
                if np.isfinite(v):
                    extra.append((sign * v, xv))
                    s_lo, s_hi = min(s_lo, sign * v), max(s_hi, sign * v)
        c = _reached(kk.rule, s_lo, s_hi, t)
        if c is None:
            if not kk.quiet and len(out) < 64:
                good = kk.good.format(rng=f"within [{s_lo:.3g}, {s_hi:.3g}]")
                out.append(f"{_describe(kk.node, x, states)} in {_where(kk.node, part, x)}: smooth on X, {good}")
            continue
        fn = ca.Function("s", [x], [kk.s])
        exact = np.flatnonzero(ok & (np.abs(vals - c) <= t))
        at = X[:, exact[0]] if exact.size else _sign_change_point(np.where(ok, vals - c, 0.0), X,
                                                                  lambda z: float(fn(z)) - c)
        if at is None:
            cand = [(abs(vals[i] - c), X[:, i]) for i in np.flatnonzero(ok)] + [(abs(v - c), p) for v, p in extra]
            at = min(cand, key=lambda e: e[0])[1]
        crossed = s_lo < c - t and s_hi > c + t
        bad = kk.bad.format(sign="changes sign" if crossed else "reaches 0", cross="cross" if crossed else "meet", c=c)
        what = "is singular on the domain" if kk.singular else "is not smooth on the domain"
        raise LinearizationError(
            f"{_where(kk.node, part, x)}: {_describe(kk.node, x, states)} {what} (Assumption 1: f, g, h smooth on X): "
            f"{bad} at x={_fmt(at)}")
    return tuple(out)


def _check_model_finite(system: System, X: np.ndarray) -> dict:
    """f, g, h (or the mechanical factors and h) finite at every sample; their norms per sample, by name."""
    norms = {}
    for name, expr, rows, cols in _parts(system):
        expr = ca.sparsify(expr)  # SX.zeros(n, p) holds n p explicit zeros
        if expr.nnz() == 0:
            norms[name] = np.zeros(X.shape[1])
            continue
        vals = _eval_nz(ca.Function("q", [system.x], [expr]), X)
        bad = ~np.isfinite(vals)
        if np.any(bad):
            j, k = (int(v[0]) for v in np.nonzero(bad))
            raise _not_finite(_entry(name, expr, rows, cols, k), vals[j, k], X[:, j])
        norms[name] = _rownorm(vals)
    return norms


# ----------------------------------------------------------------------------- relative degree (Assumption 2)
def _power(k: int) -> str:
    return "h" if k == 0 else "L_f h" if k == 1 else f"L_f^{k} h"


def _cs_ratio(value: ca.SX, grad: ca.SX, x: ca.SX, X: np.ndarray, field_norm: np.ndarray, first, tol: float) -> float:
    """Largest ``|value| / (|grad| |field|)`` over the samples, for ``value = grad . field`` (0 where value is 0).

    Cauchy-Schwarz bounds ``|grad . field|`` by ``|grad| |field|``: the ratio is
    the cosine of the angle between the two, whatever their size. Evaluated
    at the samples ``first`` (a few, chosen to be decisive) and, only when the
    ratio is at most ``tol`` there, at every sample (above ``tol`` the value
    returned is a lower bound).
    """
    fn = ca.Function("cs", [x], [ca.vertcat(ca.vec(value), ca.vec(grad))])
    nv = ca.vec(value).nnz()
    ratio = 0.0
    for cols in (np.asarray(first, dtype=int), np.arange(X.shape[1])):
        vals = _eval_nz(fn, X[:, cols])
        top, grad_norm = _rownorm(vals[:, :nv]), _rownorm(vals[:, nv:])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = float(np.max(np.where(top > 0, top / grad_norm / field_norm[cols], 0.0), initial=0.0))
        if not ratio <= tol or cols.size == X.shape[1]:
            return ratio
    return ratio


def _output_degree(system: System, i: int, X: np.ndarray, opts: LinearizationOptions, simp: _Simplifier,
                   norms_fg: Tuple[np.ndarray, np.ndarray]):
    """Relative degree of output i, its Lie derivatives up to r_i, and how each test was decided."""
    x = system.x
    # with a mechanical form, L_g L_f^k h = (d L_f^k h / dx) gB M^{-1} vanishes exactly when
    # (d L_f^k h / dx) gB does (M is nonsingular), and then L_f^{k+1} h = (d L_f^k h / dx) f0:
    # the chain up to L_f^{r-1} h never meets M^{-1}
    f, g = (system.form.f0, system.form.gB) if system.form is not None else (system.f, system.g)
    f_norm, g_norm = norms_fg
    name = system.output_names[i]
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    spread = np.unique(np.linspace(0, X.shape[1] - 1, min(X.shape[1], 64)).astype(int))
    phi = system.h[i]
    chain = [phi]
    decided = []
    for k in range(system.n):
        label = "L_g h" if k == 0 else "L_g L_f h" if k == 1 else f"L_g L_f^{k} h"
        here, after = _power(k), _power(k + 1)  # L_f^k h, L_f^(k+1) h
        grad = ca.jacobian(phi, x)
        row = simp(ca.mtimes(grad, g))
        zero = row.nnz() == 0 or row.is_zero()
        if not zero:
            fn = ca.Function("row", [x], [row])
            _log.info("output %s: %s (%d instructions) at %d samples", name, label, fn.n_instructions(), X.shape[1])
            vals = _eval_columns(fn, X)
            norms = _rownorm(vals)
            if not np.all(np.isfinite(norms)):
                j = int(np.flatnonzero(~np.isfinite(norms))[0])
                raise LinearizationError(
                    f"output {name}: {label} is not finite at x={_fmt(X[:, j])} (is f, g or h singular on the domain?)"
                )
            scale = float(norms.max())
            cosine = _cs_ratio(row, grad, x, X, g_norm, _stable_order(-norms)[:64], opts.zero_tol)
            if cosine <= opts.zero_tol:
                zero = True
                decided.append(f"{name}: {label} == 0 (numerical: |{label}| <= {cosine:.1e} |grad {here}| |g| at "
                               f"{X.shape[1]} samples, max {scale:.2e})")
        else:
            decided.append(f"{name}: {label} == 0 (symbolic)")
            _log.info("output %s: %s == 0 (symbolic)", name, label)
        if zero:
            phi = simp(ca.mtimes(grad, f))
            if phi.nnz() and not phi.is_zero():
                cosine = _cs_ratio(phi, grad, x, X, f_norm, spread, opts.zero_tol)
                if 0 < cosine <= opts.zero_tol:
                    raise LinearizationError(
                        f"output {name}: no relative degree: {after} is zero to round-off on the domain "
                        f"(|{after}| <= {cosine:.1e} |grad {here}| |f| at every sample) and L_g L_f^j h == 0 for "
                        f"j <= {k}: the input does not reach this output")
            chain.append(phi)
            continue
        j = int(np.argmin(norms))
        vmin, where = float(norms[j]), X[:, j]
        if opts.refine and vmin > opts.zero_tol * scale and system.p == 1:
            xz = _sign_change_point(vals[:, 0], X, lambda z: float(fn(z)))
            if xz is not None:
                vmin, where = abs(float(fn(xz))), xz
                if not np.isfinite(vmin):
                    raise _not_finite(f"output {name}: {label}", vmin, xz)
        if opts.refine and vmin > opts.zero_tol * scale:
            sq = ca.sumsqr(row)
            starts = [X[:, jj] for jj in np.argsort(norms)[:5]]
            v, xv = _refine_min(_value_and_gradient(sq, x), starts, lo, up, polish_below=1e-6 * scale ** 2)
            if np.sqrt(max(v, 0.0)) < vmin:
                vmin, where = float(np.sqrt(max(v, 0.0))), xv
        if vmin <= opts.zero_tol * scale:
            raise LinearizationError(
                f"output {name}: relative degree not well defined on the domain: {label} vanishes at "
                f"x={_fmt(where)} but not everywhere (max norm {scale:.3g})"
            )
        decided.append(f"{name}: {label} != 0 on the domain (min norm {vmin:.3g} over samples and local search)")
        return k + 1, tuple(chain), tuple(decided)
    raise LinearizationError(
        f"output {name}: no relative degree: L_g L_f^k h vanishes identically for k = 0..{system.n - 1}"
        " (the input does not reach this output)"
    )


# ------------------------------------------------------------------------------------- decoupling matrix A
def _inv_cond(M: np.ndarray) -> float:
    s = np.linalg.svd(M, compute_uv=False)
    return float(s[-1] / max(s[0], np.finfo(float).tiny))


def _sampled_svd(fn: ca.Function, X: np.ndarray, what: str, chunk: int = 512):
    """Singular values (N x min(m, p)) and, when square, determinants of ``fn(x)`` at the samples."""
    sp = fn.sparsity_out(0)
    m, p = sp.size1(), sp.size2()
    idx = np.array(sp.find(), dtype=int)
    svs, dets = [], []
    allnz = _eval_nz(fn, X)
    for s in range(0, X.shape[1], chunk):
        nz = allnz[s:s + chunk]
        flat = np.zeros((nz.shape[0], m * p))
        flat[:, idx] = nz
        mats = flat.reshape(-1, p, m).transpose(0, 2, 1)
        good = np.all(np.isfinite(flat), axis=1)
        if not np.all(good):
            j = int(np.flatnonzero(~good)[0])
            raise LinearizationError(f"{what} is not finite at x={_fmt(X[:, s + j])}")
        svs.append(np.linalg.svd(mats, compute_uv=False))
        if m == p:
            dets.append(np.linalg.det(mats))
    return np.vstack(svs), (np.concatenate(dets) if dets else None)


def _sampled_conditioning(system: System, Abar: ca.SX, M: ca.SX, X: np.ndarray, chunk: int = 512):
    """Smallest singular value and worst condition number of ``A = Abar M^{-1}`` over the samples."""
    m, p = Abar.shape
    fn = ca.Function("AM", [system.x], [ca.densify(ca.horzcat(Abar.T, M))])
    svs = []
    allnz = _eval_nz(fn, X)
    for s in range(0, X.shape[1], chunk):
        vals = allnz[s:s + chunk]
        both = vals.reshape(-1, m + p, p).transpose(0, 2, 1)  # per sample: [Abar' M] stacked, p x (m + p)
        Abar_t, Mv = both[:, :, :m], both[:, :, m:]
        A = np.linalg.solve(np.transpose(Mv, (0, 2, 1)), Abar_t).transpose(0, 2, 1)  # (M' \ Abar')' = Abar M^-1
        svs.append(np.linalg.svd(A, compute_uv=False))
    sv = np.vstack(svs)
    inv = sv[:, -1] / sv[:, 0]
    j = _first_near_min(inv)
    return float(sv[:, -1].min()), float(1.0 / inv[j]), tuple(float(v) for v in X[:, j])


def _hadamard(A: ca.SX, x: ca.SX):
    """``z -> (det(A A') / prod_i |a_i|^2, gradient)``; the gradient by one reverse sweep through ``A``."""
    m, p = A.shape
    w = ca.SX.sym("w", m * p)
    fn = ca.Function("A_vjp", [x, w], [ca.densify(A), ca.jtimes(ca.vec(A), x, w, True)])

    def ratio(z):
        Av = np.array(fn(z, np.zeros(m * p))[0], dtype=float)
        if not np.all(np.isfinite(Av)):
            return np.inf, np.zeros(z.size)
        G, rows = Av @ Av.T, np.sum(Av * Av, axis=1)
        sign, logdet = np.linalg.slogdet(G)
        if sign <= 0 or np.any(rows <= 0):
            return 0.0, np.zeros(z.size)
        r = float(np.exp(logdet - np.sum(np.log(rows))))
        dA = 2.0 * r * (np.linalg.solve(G, Av) - Av / rows[:, None])  # d ratio / dA
        return r, np.array(fn(z, dA.ravel(order="F"))[1], dtype=float).ravel()
    return ratio


def _check_decoupling(system: System, A: ca.SX, X: np.ndarray, opts: LinearizationOptions,
                      what: str = "decoupling matrix A", rows: Optional[Tuple[str, ...]] = None):
    """Rank of A on the domain: sampled inverse condition numbers, a sign change of det A
    between samples (p = m), and a local search on the Hadamard ratio det(A A') / prod |a_i|^2."""
    x = system.x
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    m, p = A.shape
    fn = ca.Function("A", [x], [A])
    _log.info("%s (%d x %d) at %d samples", what, m, p, X.shape[1])
    sv, dets = _sampled_svd(fn, X, what)
    inv_cond = sv[:, -1] / np.maximum(sv[:, 0], np.finfo(float).tiny)
    j = _first_near_min(inv_cond)
    worst, where = float(inv_cond[j]), X[:, j]
    dense = _dense_at(fn)

    def A_at(z):
        M = dense(z)
        if not np.all(np.isfinite(M)):
            raise LinearizationError(f"{what} is not finite at x={_fmt(z)}")
        return M
    if opts.refine and worst > opts.rank_tol and m == p:
        xz = _sign_change_point(dets, X, lambda z: float(np.linalg.det(A_at(z))))
        if xz is not None:
            worst, where = _inv_cond(A_at(xz)), xz
    if opts.refine and worst > opts.rank_tol and m > 1:
        starts = [X[:, jj] for jj in _stable_order(inv_cond)[:3]]
        _, xv = _refine_min(_hadamard(A, x), starts, lo, up, iters=100, polish_below=1e-6)
        v = _inv_cond(A_at(xv))
        if v < worst:
            worst, where = v, xv
    cond = np.inf if worst == 0 else 1.0 / worst
    if worst <= opts.rank_tol:
        # outputs whose rows of A are linearly dependent there: the support of a left null vector
        u_left = np.linalg.svd(A_at(where))[0][:, -1]
        rows = rows or tuple(f"outputs {nm}" for nm in system.output_names)
        names = [rows[i].split(" ", 1)[1] for i in np.flatnonzero(np.abs(u_left) > 1e-6)]
        raise LinearizationError(
            f"{what} has rank < {'p' if rows[0].startswith('inputs') else 'm'} = {m} on the domain: "
            f"sigma_min/sigma_max = {worst:.3g} "
            f"<= rank_tol {opts.rank_tol:g} at x={_fmt(where)}, rows of {rows[0].split(' ', 1)[0]} "
            f"{', '.join(names)} dependent (worst condition number {cond:.3g})"
        )
    return float(sv[:, -1].min()), cond, tuple(float(v) for v in where)


def _check_chain_finite(system: System, chains, b: ca.SX, X: np.ndarray) -> None:
    """The normal-form coordinates ``xi`` (``L_f^k h_i``, k < r_i) and ``b`` finite at every sample."""
    labels, exprs = [], []
    for i, nm in enumerate(system.output_names):
        for k, e in enumerate(chains[i]):
            labels.append(f"output {nm}: xi entry L_f^{k} h" if k else f"output {nm}: h")
            exprs.append(e)
        labels.append(f"output {nm}: b = L_f^{len(chains[i])} h")
        exprs.append(b[i])
    vals = _eval_columns(ca.Function("xib", [system.x], [ca.vertcat(*exprs)]), X)
    bad = ~np.isfinite(vals)
    if np.any(bad):
        j, k = (int(v[0]) for v in np.nonzero(bad))
        raise _not_finite(labels[k], vals[j, k], X[:, j])


# ------------------------------------------------------------------------------------------------ linearize
def linearize(system: System, allow_internal_dynamics: bool = False,
              options: Optional[LinearizationOptions] = None) -> Linearization:
    """Vector relative degree, decoupling matrix ``A``, ``b`` and normal-form coordinates.

    Implements eqs. ``linear`` and ``linear_c`` of the paper and checks
    Assumption 2 on the domain (see the module docstring for how).

    Parameters
    ----------
    system : System
        The model.
    allow_internal_dynamics : bool
        Accept ``sum(r_i) < n``; the dimension is then reported in
        ``internal_dynamics_dim`` (the paper's design then only holds if the
        zero dynamics are stable, which is not checked).
    options : LinearizationOptions, optional
        Tolerances and sampling.

    Returns
    -------
    Linearization

    Raises
    ------
    LinearizationError
        f, g or h not finite or not smooth somewhere on the domain (Assumption
        1), relative degree not well defined on the domain, decoupling matrix
        of rank < m somewhere, ``xi``, ``b`` or ``A`` not finite at a sample, a
        domain too narrow to sample, or internal dynamics when not allowed; the
        message names the quantity and a point of the domain where it fails.
    DesignError
        ``options`` is not a :class:`LinearizationOptions`.

    Examples
    --------
    >>> import casadi as ca, esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> s = es.System(name="di", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0],
    ...               domain=([-1, -1], [1, 1]))
    >>> es.linearize(s).relative_degree
    (2,)
    """
    if not isinstance(system, System):
        raise TypeError(f"linearize() needs an esiac_sym.System, got {type(system).__name__}")
    if options is not None and not isinstance(options, LinearizationOptions):
        raise DesignError(f"linearization options must be an es.LinearizationOptions, got {type(options).__name__}")
    opts = options or LinearizationOptions()
    try:
        return _linearize(system, allow_internal_dynamics, opts)
    finally:
        _DM.entries = []  # the samples' DM copies


def _linearize(system: System, allow_internal_dynamics: bool, opts: LinearizationOptions) -> Linearization:
    X = sample_domain(system.domain[0], system.domain[1], opts)
    _log.info("linearize %s: n = %d, m = %d, p = %d; %d samples of the domain", system.name, system.n, system.m,
              system.p, X.shape[1])
    norms = _check_model_finite(system, X)
    smooth = _check_smoothness(system, X, opts)
    simp = _Simplifier(system.x)
    norms_fg = (norms["f"], norms["g"]) if system.form is None else (norms["form.f0"], norms["form.gB"])
    degrees, chains, tests = [], [], []
    for i in range(system.m):
        r, chain, decided = _output_degree(system, i, X, opts, simp, norms_fg)
        degrees.append(r)
        chains.append(chain)
        tests.append(decided)
        _log.info("output %s: relative degree %d", system.output_names[i], r)
    total = sum(degrees)
    internal = system.n - total
    if internal > 0 and not allow_internal_dynamics:
        each = ", ".join(f"{nm}: {r}" for nm, r in zip(system.output_names, degrees))
        raise LinearizationError(
            f"relative degree {tuple(degrees)} ({each}) sums to {total} < n = {system.n}: internal dynamics of dimension "
            f"{internal} (not fully linearizable; pass allow_internal_dynamics=True to accept)"
        )
    x, form = system.x, system.form
    extra_checks = {}
    xi = ca.vertcat(*[e for i in range(system.m) for e in chains[i]])
    last = [chains[i][-1] for i in range(system.m)]  # L_f^{r_i - 1} h_i
    mech = None
    if form is None:
        A = ca.vertcat(*[simp(_lie(phi, x, system.g)) for phi in last])
        b = ca.vertcat(*[simp(_lie(phi, x, system.f)) for phi in last])
        min_sigma, cond, where = _check_decoupling(system, A, X, opts)
    else:
        # A = Abar M^{-1}, b = c + Abar M^{-1} fM with Abar = d(last)/dx gB, c = d(last)/dx f0
        Abar = ca.vertcat(*[simp(_lie(phi, x, form.gB)) for phi in last])
        c = ca.vertcat(*[simp(_lie(phi, x, form.f0)) for phi in last])
        _, m_cond, _ = _check_decoupling(system, form.M, X, opts, what="matrix M of the mechanical form",
                                         rows=tuple(f"inputs {nm}" for nm in system.input_names))
        _check_decoupling(system, Abar, X, opts, what="decoupling matrix A = Abar M^-1 (Abar)")
        A = ca.solve(form.M.T, Abar.T).T
        # what the summary reports is A itself, sampled numerically (A = Abar M^-1 per point)
        min_sigma, cond, where = _sampled_conditioning(system, Abar, form.M, X)
        extra_checks = {"M_worst_condition_number": m_cond}
        b = c + ca.mtimes(A, form.fM)
        mech = MechanicalDecoupling(Abar=Abar, c=c, M=form.M, fM=form.fM, apply=form.apply)
    _check_chain_finite(system, chains, b, X)
    chains = [chains[i] + (b[i],) for i in range(system.m)]
    checks = AssumptionChecks(
        n_samples=X.shape[1],
        zero_tests=tuple(tests),
        min_sigma=min_sigma,
        worst_condition=cond,
        worst_condition_point=where,
        options=opts,
        extra=tuple(sorted(extra_checks.items())),
        smoothness=smooth,
        notes=simp.notes(),
    )
    return Linearization(
        system=system,
        relative_degree=tuple(degrees),
        A=ca.Function("A", [x], [A], ["x"], ["A"]),
        b=ca.Function("b", [x], [b], ["x"], ["b"]),
        xi=ca.Function("xi", [x], [xi], ["x"], ["xi"]),
        internal_dynamics_dim=internal,
        lie=tuple(chains),
        A_expr=A,
        b_expr=b,
        xi_expr=xi,
        checks=checks,
        mechanical=mech,
    )
