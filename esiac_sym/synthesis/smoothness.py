"""Design stage, step 1b: Assumption 1 on the domain -- smooth and finite model expressions.

Non-smooth and singular operations of ``f``, ``g``, ``h`` (or of a mechanical
form's factors) are found in the expression graph; each is refused when the
domain reaches its kink or singularity (samples, then a bounded local search
near the closest), and stated as harmless when it does not. ``f``, ``g`` and
``h`` must be finite at every sample. Called by :func:`esiac_sym.synthesis.lie.linearize`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, List, Optional, Tuple

import casadi as ca
import numpy as np

from ..errors import LinearizationError
from ..model.system import System
from .sampling import (LinearizationOptions, eval_nonzeros, fmt_point, not_finite_error, refine_min, row_norms,
    sign_change_point, stable_order, value_and_gradient)

__all__ = ["check_smoothness", "check_model_finite"]

_log = logging.getLogger(__name__)

#: Most local searches between the samples of the smoothness check (the kinks nearest their sampled range first).
_MAX_SEARCHES = 32

# ------------------------------------------------------------------------------ smoothness (Assumption 1)
# rules: when the decisive quantity s, sampled over [lo, hi] (tolerance t), reaches the kink
_ZERO, _POS, _LT, _LE, _EQ, _FLOOR, _CEIL, _TRUNC, _ROUND = range(9)
_NAMES = {ca.OP_FABS: "fabs", ca.OP_SIGN: "sign", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_COPYSIGN: "copysign",
          ca.OP_HYPOT: "hypot", ca.OP_ATAN2: "atan2", ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!=",
          ca.OP_NOT: "!", ca.OP_AND: "&&", ca.OP_OR: "||", ca.OP_IF_ELSE_ZERO: "if_else", ca.OP_FLOOR: "floor",
          ca.OP_CEIL: "ceil", ca.OP_FMOD: "fmod", ca.OP_REMAINDER: "remainder"}
_SINGULAR = {ca.OP_DIV: "division", ca.OP_INV: "1/x", ca.OP_LOG: "log", ca.OP_SQRT: "sqrt", ca.OP_POW: "pow",
             ca.OP_CONSTPOW: "pow", ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATANH: "atanh",
             ca.OP_ERFINV: "erfinv", ca.OP_ACOSH: "acosh", ca.OP_LOG1P: "log1p", ca.OP_TAN: "tan"}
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


def check_smoothness(system: System, X: np.ndarray, opts: LinearizationOptions) -> Tuple[str, ...]:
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
    S = eval_nonzeros(ca.Function("kinks", [x], [ca.vertcat(*[kk.s for kk, _ in kinks])]), X)
    ranges = []
    for j, (kk, _) in enumerate(kinks):
        ok = np.isfinite(S[:, j])
        lo_s, hi_s = (float(S[ok, j].min()), float(S[ok, j].max())) if np.any(ok) else (np.nan, np.nan)
        open_ = np.any(ok) and _reached(kk.rule, lo_s, hi_s, opts.zero_tol * max(abs(lo_s), abs(hi_s))) is None
        ranges.append((lo_s, hi_s, _gap(kk.rule, lo_s, hi_s) if open_ else np.inf))
    # local searches between the samples for the kinks nearest the sampled ranges (at most _MAX_SEARCHES)
    gaps = np.array([r[2] for r in ranges])
    search = (set(int(j) for j in np.argsort(gaps, kind="stable")[:_MAX_SEARCHES] if gaps[j] < 1) if opts.refine
              else set())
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
                starts = [X[:, c] for c in stable_order(sign * np.where(ok, vals, np.inf))[:3]]
                v, xv = refine_min(value_and_gradient(kk.s, x, sign), starts, lo, up, polish_below=-np.inf)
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
        at = X[:, exact[0]] if exact.size else sign_change_point(np.where(ok, vals - c, 0.0), X,
                                                                  lambda z: float(fn(z)) - c)
        if at is None:
            cand = [(abs(vals[i] - c), X[:, i]) for i in np.flatnonzero(ok)] + [(abs(v - c), p) for v, p in extra]
            at = min(cand, key=lambda e: e[0])[1]
        crossed = s_lo < c - t and s_hi > c + t
        bad = kk.bad.format(sign="changes sign" if crossed else "reaches 0", cross="cross" if crossed else "meet", c=c)
        what = "is singular on the domain" if kk.singular else "is not smooth on the domain"
        raise LinearizationError(
            f"{_where(kk.node, part, x)}: {_describe(kk.node, x, states)} {what} (Assumption 1: f, g, h smooth on X): "
            f"{bad} at x={fmt_point(at)}")
    return tuple(out)


def check_model_finite(system: System, X: np.ndarray) -> dict:
    """f, g, h (or the mechanical factors and h) finite at every sample; their norms per sample, by name."""
    norms = {}
    for name, expr, rows, cols in _parts(system):
        expr = ca.sparsify(expr)  # SX.zeros(n, p) holds n p explicit zeros
        if expr.nnz() == 0:
            norms[name] = np.zeros(X.shape[1])
            continue
        vals = eval_nonzeros(ca.Function("q", [system.x], [expr]), X)
        bad = ~np.isfinite(vals)
        if np.any(bad):
            j, k = (int(v[0]) for v in np.nonzero(bad))
            raise not_finite_error(_entry(name, expr, rows, cols, k), vals[j, k], X[:, j])
        norms[name] = row_norms(vals)
    return norms
