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

import logging
from dataclasses import dataclass, field
from typing import Any, Optional, Tuple

import casadi as ca
import numpy as np

from ..numbers import round_sig
from ..errors import DesignError, LinearizationError
from ..model.system import System
from .sampling import (LinearizationOptions, DM_CACHE, dense_at, eval_columns, eval_nonzeros, first_near_min, fmt_point,
    lie_derivative, not_finite_error, refine_min, row_norms, sign_change_point, stable_order, value_and_gradient,
    sample_domain)
from .smoothness import check_model_finite, check_smoothness

__all__ = ["Linearization", "MechanicalDecoupling", "LinearizationOptions", "AssumptionChecks", "linearize",
           "sample_domain", "SIMPLIFY_MAX_INSTRUCTIONS", "SIMPLIFY_BUDGET"]

_log = logging.getLogger(__name__)

#: Largest expression (CasADi instructions) given to ``ca.simplify`` (about 0.3 s at this size).
SIMPLIFY_MAX_INSTRUCTIONS = 10_000
#: Total simplification work per linearization, as the sum of squared expression sizes (some 10 s).
SIMPLIFY_BUDGET = 3e9


@dataclass(frozen=True)
class AssumptionChecks:
    """What was checked on the domain and what was found.

    ``smoothness`` states each non-smooth operation of ``f``, ``g``, ``h`` and
    why it is smooth on X; ``notes`` says what was bounded (simplification
    skipped for large expressions). Both enter :meth:`to_dict` only when not
    empty, so the record of a smooth, small model is as it was.

    Made by :func:`linearize` (``Linearization.checks``).

    Parameters
    ----------
    n_samples : int
        Number of sample points of the domain.
    zero_tests : tuple of tuple of str
        Per output, how each test of the relative degree was decided, e.g.
        ``"y1: L_g h == 0 (symbolic)"``.
    min_sigma : float
        Smallest singular value of the decoupling matrix ``A`` over the samples.
    worst_condition : float
        Its largest condition number ``sigma_max / sigma_min`` over the samples
        and, without a mechanical form, the bisection and local searches.
    worst_condition_point : tuple of float
        The point of the domain where it was found.
    options : LinearizationOptions
        The tolerances and sampling used.
    extra : tuple of (str, float)
        Further numbers for the record (mechanical form: ``M_worst_condition_number``).
    smoothness : tuple of str
        Each non-smooth operation of ``f``, ``g``, ``h`` and why it is smooth on X.
    notes : tuple of str
        What was bounded (simplification skipped for large expressions).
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

    Parameters
    ----------
    system : System
        The model linearized.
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

    Attributes
    ----------
    internal_dynamics : int
        Alias of ``internal_dynamics_dim``.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> lin = es.linearize(pendulum)
    >>> lin.relative_degree, lin.internal_dynamics_dim
    ((2,), 0)
    >>> float(lin.A([0.1, 0.0])), round(float(lin.b([0.1, 0.0])), 6), lin.xi([0.1, 0.2]).full().ravel().tolist()
    (1.0, -0.978367, [0.1, 0.2])
    >>> lin.checks.zero_tests[0][0]
    'y1: L_g h == 0 (symbolic)'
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
        vals = eval_nonzeros(fn, X[:, cols])
        top, grad_norm = row_norms(vals[:, :nv]), row_norms(vals[:, nv:])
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
            vals = eval_columns(fn, X)
            norms = row_norms(vals)
            if not np.all(np.isfinite(norms)):
                j = int(np.flatnonzero(~np.isfinite(norms))[0])
                raise LinearizationError(
                    f"output {name}: {label} is not finite at x={fmt_point(X[:, j])} "
                    "(is f, g or h singular on the domain?)"
                )
            scale = float(norms.max())
            cosine = _cs_ratio(row, grad, x, X, g_norm, stable_order(-norms)[:64], opts.zero_tol)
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
            xz = sign_change_point(vals[:, 0], X, lambda z: float(fn(z)))
            if xz is not None:
                vmin, where = abs(float(fn(xz))), xz
                if not np.isfinite(vmin):
                    raise not_finite_error(f"output {name}: {label}", vmin, xz)
        if opts.refine and vmin > opts.zero_tol * scale:
            sq = ca.sumsqr(row)
            starts = [X[:, jj] for jj in np.argsort(norms)[:5]]
            v, xv = refine_min(value_and_gradient(sq, x), starts, lo, up, polish_below=1e-6 * scale ** 2)
            if np.sqrt(max(v, 0.0)) < vmin:
                vmin, where = float(np.sqrt(max(v, 0.0))), xv
        if vmin <= opts.zero_tol * scale:
            raise LinearizationError(
                f"output {name}: relative degree not well defined on the domain: {label} vanishes at "
                f"x={fmt_point(where)} but not everywhere (max norm {scale:.3g})"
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
    allnz = eval_nonzeros(fn, X)
    for s in range(0, X.shape[1], chunk):
        nz = allnz[s:s + chunk]
        flat = np.zeros((nz.shape[0], m * p))
        flat[:, idx] = nz
        mats = flat.reshape(-1, p, m).transpose(0, 2, 1)
        good = np.all(np.isfinite(flat), axis=1)
        if not np.all(good):
            j = int(np.flatnonzero(~good)[0])
            raise LinearizationError(f"{what} is not finite at x={fmt_point(X[:, s + j])}")
        svs.append(np.linalg.svd(mats, compute_uv=False))
        if m == p:
            dets.append(np.linalg.det(mats))
    return np.vstack(svs), (np.concatenate(dets) if dets else None)


def _sampled_conditioning(system: System, Abar: ca.SX, M: ca.SX, X: np.ndarray, chunk: int = 512):
    """Smallest singular value and worst condition number of ``A = Abar M^{-1}`` over the samples."""
    m, p = Abar.shape
    fn = ca.Function("AM", [system.x], [ca.densify(ca.horzcat(Abar.T, M))])
    svs = []
    allnz = eval_nonzeros(fn, X)
    for s in range(0, X.shape[1], chunk):
        vals = allnz[s:s + chunk]
        both = vals.reshape(-1, m + p, p).transpose(0, 2, 1)  # per sample: [Abar' M] stacked, p x (m + p)
        Abar_t, Mv = both[:, :, :m], both[:, :, m:]
        A = np.linalg.solve(np.transpose(Mv, (0, 2, 1)), Abar_t).transpose(0, 2, 1)  # (M' \ Abar')' = Abar M^-1
        svs.append(np.linalg.svd(A, compute_uv=False))
    sv = np.vstack(svs)
    inv = sv[:, -1] / sv[:, 0]
    j = first_near_min(inv)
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
    j = first_near_min(inv_cond)
    worst, where = float(inv_cond[j]), X[:, j]
    dense = dense_at(fn)

    def A_at(z):
        M = dense(z)
        if not np.all(np.isfinite(M)):
            raise LinearizationError(f"{what} is not finite at x={fmt_point(z)}")
        return M
    if opts.refine and worst > opts.rank_tol and m == p:
        xz = sign_change_point(dets, X, lambda z: float(np.linalg.det(A_at(z))))
        if xz is not None:
            worst, where = _inv_cond(A_at(xz)), xz
    if opts.refine and worst > opts.rank_tol and m > 1:
        starts = [X[:, jj] for jj in stable_order(inv_cond)[:3]]
        _, xv = refine_min(_hadamard(A, x), starts, lo, up, iters=100, polish_below=1e-6)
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
            f"<= rank_tol {opts.rank_tol:g} at x={fmt_point(where)}, rows of {rows[0].split(' ', 1)[0]} "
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
    vals = eval_columns(ca.Function("xib", [system.x], [ca.vertcat(*exprs)]), X)
    bad = ~np.isfinite(vals)
    if np.any(bad):
        j, k = (int(v[0]) for v in np.nonzero(bad))
        raise not_finite_error(labels[k], vals[j, k], X[:, j])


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
        Relative degree, ``A``, ``b``, ``xi`` (CasADi functions of ``x``), the
        Lie derivatives and how each assumption was decided (``checks``).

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
        DM_CACHE.entries = []  # the samples' DM copies


def _linearize(system: System, allow_internal_dynamics: bool, opts: LinearizationOptions) -> Linearization:
    X = sample_domain(system.domain[0], system.domain[1], opts)
    _log.info("linearize %s: n = %d, m = %d, p = %d; %d samples of the domain", system.name, system.n, system.m,
              system.p, X.shape[1])
    norms = check_model_finite(system, X)
    smooth = check_smoothness(system, X, opts)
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
            f"relative degree {tuple(degrees)} ({each}) sums to {total} < n = {system.n}: "
            f"internal dynamics of dimension {internal} (not fully linearizable; "
            "pass allow_internal_dynamics=True to accept)"
        )
    x, form = system.x, system.form
    extra_checks = {}
    xi = ca.vertcat(*[e for i in range(system.m) for e in chains[i]])
    last = [chains[i][-1] for i in range(system.m)]  # L_f^{r_i - 1} h_i
    mech = None
    if form is None:
        A = ca.vertcat(*[simp(lie_derivative(phi, x, system.g)) for phi in last])
        b = ca.vertcat(*[simp(lie_derivative(phi, x, system.f)) for phi in last])
        min_sigma, cond, where = _check_decoupling(system, A, X, opts)
    else:
        # A = Abar M^{-1}, b = c + Abar M^{-1} fM with Abar = d(last)/dx gB, c = d(last)/dx f0
        Abar = ca.vertcat(*[simp(lie_derivative(phi, x, form.gB)) for phi in last])
        c = ca.vertcat(*[simp(lie_derivative(phi, x, form.f0)) for phi in last])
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
