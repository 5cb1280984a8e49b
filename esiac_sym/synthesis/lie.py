"""Design stage, step 1: input-output linearization by Lie derivatives (eqs. ``linear``, ``linear_c``).

For each output ``h_i`` the relative degree ``r_i`` is the smallest ``k + 1``
with ``L_g L_f^k h_i`` not identically zero. The paper's Assumption 2 needs
it *well defined at every point of X*; Sec. 3 needs the decoupling matrix
``A[i, j] = L_{g_j} L_f^{r_i - 1} h_i`` nonsingular on X and ``sum r_i = n``.

How the assumptions are decided (the numbers are :class:`LinearizationOptions`):

* "identically zero": the expression is structurally zero after CasADi's
  simplification, or it is below ``zero_tol`` (absolute) at every sample;
* "vanishes somewhere": the smallest sampled norm is below ``zero_tol`` times
  the largest, or (single input) the expression changes sign between two
  samples and bisection finds the zero, or a bounded local minimization of
  ``||L_g L_f^k h_i||^2`` started from the five smallest samples reaches that
  level;
* "A singular somewhere": the inverse condition number ``sigma_min / sigma_max``
  of ``A`` is below ``rank_tol`` at a sample, at a zero of ``det A`` located by
  bisection between two samples where it has opposite signs (p = m; the box is
  connected, so such a zero exists), or at the minimum of the Hadamard ratio
  ``det(A A') / prod_i |a_i|^2`` found by a bounded local search from the
  three worst samples.

Samples: the centre of the box, its corners (all of them up to n = 10, else
1024 drawn at random), a regular grid (as fine as ``grid_points`` allows, at
least 3 per axis) and ``random_points`` uniform points from a fixed seed, so
the decision is deterministic.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

import casadi as ca
import numpy as np

from ..artifacts import round_sig
from ..errors import LinearizationError
from ..model.system import System

__all__ = ["Linearization", "MechanicalDecoupling", "LinearizationOptions", "AssumptionChecks", "linearize", "sample_domain"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinearizationOptions:
    """Tolerances and sampling of the assumption checks (see the module docstring)."""

    zero_tol: float = 1e-9
    rank_tol: float = 1e-9
    random_points: int = 1000
    grid_points: int = 4096
    max_corners: int = 1024
    seed: int = 0
    refine: bool = True

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class AssumptionChecks:
    """What was checked on the domain and what was found."""

    n_samples: int
    zero_tests: Tuple[Tuple[str, ...], ...]
    min_sigma: float
    worst_condition: float
    worst_condition_point: Tuple[float, ...]
    options: LinearizationOptions
    extra: Tuple[Tuple[str, float], ...] = ()

    def to_dict(self) -> dict:
        return {
            **round_sig(dict(self.extra)),
            "n_samples": self.n_samples,
            "relative_degree_tests": [list(t) for t in self.zero_tests],
            "decoupling_min_singular_value": round_sig(self.min_sigma),
            "decoupling_worst_condition_number": round_sig(self.worst_condition),
            "decoupling_worst_condition_point": round_sig(list(self.worst_condition_point)),
            "options": self.options.to_dict(),
        }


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


def sample_domain(lower, upper, options: LinearizationOptions = LinearizationOptions()) -> np.ndarray:
    """Deterministic sample points of the box ``[lower, upper]``, one per column (n x N)."""
    lo = np.asarray(lower, dtype=float)
    up = np.asarray(upper, dtype=float)
    n = lo.size
    rng = np.random.default_rng(options.seed)
    pts = [0.5 * (lo + up)]
    if n <= 10 and 2 ** n <= options.max_corners:
        corners = np.array(list(itertools.product((0.0, 1.0), repeat=n)))
    else:
        corners = rng.integers(0, 2, size=(options.max_corners, n)).astype(float)
    pts.extend(lo + c * (up - lo) for c in corners)
    k = int(np.floor(options.grid_points ** (1.0 / n) + 1e-9))
    if k >= 3:
        axes = [np.linspace(lo[i], up[i], k) for i in range(n)]
        pts.extend(np.array(p) for p in itertools.product(*axes))
    elif 3 ** n <= 8 * options.grid_points:
        axes = [np.linspace(lo[i], up[i], 3) for i in range(n)]
        pts.extend(np.array(p) for p in itertools.product(*axes))
    pts.extend(lo + rng.random((options.random_points, n)) * (up - lo))
    X = np.unique(np.round(np.array(pts), 15), axis=0)
    return X.T


def _lie(expr: ca.SX, x: ca.SX, field_: ca.SX) -> ca.SX:
    """Lie derivative ``L_field expr = (d expr / dx) field`` (a row per expr entry)."""
    return ca.mtimes(ca.jacobian(expr, x), field_)


def _eval_columns(fn: ca.Function, X: np.ndarray) -> np.ndarray:
    """Evaluate an x -> matrix function at each column of X; returns N x numel."""
    out = fn.map(X.shape[1])(X)
    arr = np.array(out, dtype=float)
    rows = fn.size1_out(0) * fn.size2_out(0)
    # map stacks the outputs horizontally: (size1, size2 * N)
    return arr.reshape(fn.size1_out(0), X.shape[1], fn.size2_out(0)).transpose(1, 2, 0).reshape(X.shape[1], rows)


def _refine_min(objective, grad, starts: List[np.ndarray], lo, up, iters: int = 200,
                polish_below: float = 1e-6) -> Tuple[float, np.ndarray]:
    """Bounded local minimization of ``objective`` from each start; best value and point.

    A quick L-BFGS-B pass with default tolerances from every start; the best
    result is polished with tolerances at the floating-point floor only when it
    came below ``polish_below`` (a candidate zero), which keeps the common case
    (a function far from zero) cheap.
    """
    from scipy.optimize import minimize

    bounds = list(zip(lo, up))

    def run(x0, opts):
        try:
            res = minimize(objective, x0, jac=grad, method="L-BFGS-B", bounds=bounds, options=opts)
            return float(res.fun), np.asarray(res.x)
        except (ValueError, FloatingPointError):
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


def _fmt(point) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in point) + "]"


def _output_degree(system: System, i: int, X: np.ndarray, opts: LinearizationOptions):
    """Relative degree of output i, its Lie derivatives up to r_i, and how each test was decided."""
    x = system.x
    # with a mechanical form, L_g L_f^k h = (d L_f^k h / dx) gB M^{-1} vanishes exactly when
    # (d L_f^k h / dx) gB does (M is nonsingular), and then L_f^{k+1} h = (d L_f^k h / dx) f0:
    # the chain up to L_f^{r-1} h never meets M^{-1}
    f, g = (system.form.f0, system.form.gB) if system.form is not None else (system.f, system.g)
    name = system.output_names[i]
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    phi = system.h[i]
    chain = [phi]
    decided = []
    for k in range(system.n):
        row = ca.simplify(_lie(phi, x, g))
        label = "L_g h" if k == 0 else "L_g L_f h" if k == 1 else f"L_g L_f^{k} h"
        if row.nnz() == 0 or row.is_zero():
            decided.append(f"{name}: {label} == 0 (symbolic)")
            phi = ca.simplify(_lie(phi, x, f))
            chain.append(phi)
            continue
        fn = ca.Function("row", [x], [row])
        norms = np.linalg.norm(_eval_columns(fn, X), axis=1)
        if not np.all(np.isfinite(norms)):
            j = int(np.flatnonzero(~np.isfinite(norms))[0])
            raise LinearizationError(
                f"output {name}: {label} is not finite at x={_fmt(X[:, j])} (is f, g or h singular on the domain?)"
            )
        scale = float(norms.max())
        if scale <= opts.zero_tol:
            decided.append(f"{name}: {label} == 0 (numerical, max {scale:.2e} over {X.shape[1]} samples)")
            phi = ca.simplify(_lie(phi, x, f))
            chain.append(phi)
            continue
        j = int(np.argmin(norms))
        vmin, where = float(norms[j]), X[:, j]
        if opts.refine and vmin > opts.zero_tol * scale and system.p == 1:
            vals = _eval_columns(fn, X)[:, 0]
            xz = _sign_change_point(vals, X, lambda z: float(fn(z)))
            if xz is not None:
                vmin, where = abs(float(fn(xz))), xz
        if opts.refine and vmin > opts.zero_tol * scale:
            sq = ca.sumsqr(row)
            obj = ca.Function("obj", [x], [sq, ca.gradient(sq, x)])
            starts = [X[:, jj] for jj in np.argsort(norms)[:5]]
            v, xv = _refine_min(lambda z: float(obj(z)[0]), lambda z: np.array(obj(z)[1]).ravel(), starts, lo, up,
                                polish_below=1e-6 * scale ** 2)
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


def _bisect_sign_change(fn_scalar, xa: np.ndarray, xb: np.ndarray, iters: int = 80) -> np.ndarray:
    """A point on the segment [xa, xb] where the continuous ``fn_scalar`` changes sign."""
    fa = fn_scalar(xa)
    for _ in range(iters):
        xm = 0.5 * (xa + xb)
        fm = fn_scalar(xm)
        if fm == 0:
            return xm
        if np.sign(fm) == np.sign(fa):
            xa, fa = xm, fm
        else:
            xb = xm
    return 0.5 * (xa + xb)


def _sign_change_point(values: np.ndarray, X: np.ndarray, fn_scalar):
    """If the sampled scalar ``values`` take both signs, a zero on a segment between samples (else None).

    The box is connected, so a continuous function that is positive at one
    sample and negative at another vanishes somewhere in between.
    """
    neg, pos = np.flatnonzero(values < 0), np.flatnonzero(values > 0)
    if neg.size == 0 or pos.size == 0:
        return None
    j = int(neg[np.argmax(values[neg])])  # the negative sample closest to zero
    d = np.linalg.norm(X[:, pos] - X[:, [j]], axis=0)
    k = int(pos[np.argmin(d)])
    return _bisect_sign_change(fn_scalar, X[:, j].copy(), X[:, k].copy())


def _inv_cond(M: np.ndarray) -> float:
    s = np.linalg.svd(M, compute_uv=False)
    return float(s[-1] / max(s[0], np.finfo(float).tiny))


def _sampled_conditioning(system: System, Abar: ca.SX, M: ca.SX, X: np.ndarray):
    """Smallest singular value and worst condition number of ``A = Abar M^{-1}`` over the samples."""
    m, p = Abar.shape
    vals = _eval_columns(ca.Function("AM", [system.x], [ca.horzcat(Abar.T, M)]), X)
    both = vals.reshape(-1, m + p, p).transpose(0, 2, 1)  # per sample: [Abar' M] stacked, p x (m + p)
    Abar_t, Mv = both[:, :, :m], both[:, :, m:]
    A = np.linalg.solve(np.transpose(Mv, (0, 2, 1)), Abar_t).transpose(0, 2, 1)  # (M' \ Abar')' = Abar M^-1
    sv = np.linalg.svd(A, compute_uv=False)
    inv = sv[:, -1] / sv[:, 0]
    j = _first_near_min(inv)
    return float(sv[:, -1].min()), float(1.0 / inv[j]), tuple(float(v) for v in X[:, j])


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
    return np.argsort(np.array([float(f"{x:.{digits - 1}e}") if np.isfinite(x) else x for x in v]), kind="stable")


def _check_decoupling(system: System, A: ca.SX, X: np.ndarray, opts: LinearizationOptions,
                      what: str = "decoupling matrix A", rows: Optional[Tuple[str, ...]] = None):
    """Rank of A on the domain: sampled inverse condition numbers, a sign change of det A
    between samples (p = m), and a local search on the Hadamard ratio det(A A') / prod |a_i|^2."""
    x = system.x
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    m, p = A.shape
    fn = ca.Function("A", [x], [A])
    vals = _eval_columns(fn, X)  # rows: A flattened column-major
    mats = vals.reshape(-1, p, m).transpose(0, 2, 1)
    sv = np.linalg.svd(mats, compute_uv=False)
    if not np.all(np.isfinite(sv)):
        j = int(np.flatnonzero(~np.all(np.isfinite(sv), axis=1))[0])
        raise LinearizationError(f"{what} is not finite at x={_fmt(X[:, j])}")
    inv_cond = sv[:, -1] / np.maximum(sv[:, 0], np.finfo(float).tiny)
    j = _first_near_min(inv_cond)
    worst, where = float(inv_cond[j]), X[:, j]
    A_at = lambda z: np.array(fn(z), dtype=float)  # noqa: E731
    if opts.refine and worst > opts.rank_tol and m == p:
        xz = _sign_change_point(np.linalg.det(mats), X, lambda z: float(np.linalg.det(A_at(z))))
        if xz is not None:
            worst, where = _inv_cond(A_at(xz)), xz
    if opts.refine and worst > opts.rank_tol:
        def hadamard(z):
            M = A_at(z)
            rows = np.sum(M * M, axis=1)
            return float(np.linalg.det(M @ M.T) / max(np.prod(rows), np.finfo(float).tiny))

        starts = [X[:, jj] for jj in _stable_order(inv_cond)[:3]]
        _, xv = _refine_min(hadamard, None, starts, lo, up, iters=100, polish_below=1e-6)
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
        Relative degree not well defined on the domain, decoupling matrix of
        rank < m somewhere, or internal dynamics when not allowed; the message
        names the output and a point of the domain where it fails.

    Examples
    --------
    >>> import casadi as ca, esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> s = es.System(name="di", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0],
    ...               domain=([-1, -1], [1, 1]))
    >>> es.linearize(s).relative_degree
    (2,)
    """
    opts = options or LinearizationOptions()
    if not isinstance(system, System):
        raise TypeError(f"linearize() needs an esiac_sym.System, got {type(system).__name__}")
    X = sample_domain(system.domain[0], system.domain[1], opts)
    degrees, chains, tests = [], [], []
    for i in range(system.m):
        r, chain, decided = _output_degree(system, i, X, opts)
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
        A = ca.vertcat(*[ca.simplify(_lie(phi, x, system.g)) for phi in last])
        b = ca.vertcat(*[ca.simplify(_lie(phi, x, system.f)) for phi in last])
        min_sigma, cond, where = _check_decoupling(system, A, X, opts)
    else:
        # A = Abar M^{-1}, b = c + Abar M^{-1} fM with Abar = d(last)/dx gB, c = d(last)/dx f0
        Abar = ca.vertcat(*[ca.simplify(_lie(phi, x, form.gB)) for phi in last])
        c = ca.vertcat(*[ca.simplify(_lie(phi, x, form.f0)) for phi in last])
        _, m_cond, _ = _check_decoupling(system, form.M, X, opts, what="matrix M of the mechanical form",
                                         rows=tuple(f"inputs {nm}" for nm in system.input_names))
        _check_decoupling(system, Abar, X, opts, what="decoupling matrix A = Abar M^-1 (Abar)")
        A = ca.solve(form.M.T, Abar.T).T
        # what the summary reports is A itself, sampled numerically (A = Abar M^-1 per point)
        min_sigma, cond, where = _sampled_conditioning(system, Abar, form.M, X)
        extra_checks = {"M_worst_condition_number": m_cond}
        b = c + ca.mtimes(A, form.fM)
        mech = MechanicalDecoupling(Abar=Abar, c=c, M=form.M, fM=form.fM, apply=form.apply)
    chains = [chains[i] + (b[i],) for i in range(system.m)]
    checks = AssumptionChecks(
        n_samples=X.shape[1],
        zero_tests=tuple(tests),
        min_sigma=min_sigma,
        worst_condition=cond,
        worst_condition_point=where,
        options=opts,
        extra=tuple(sorted(extra_checks.items())),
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
