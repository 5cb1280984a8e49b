"""Human-readable design summary, printed by ``esiac-design``."""

from __future__ import annotations

from ..numbers import fmt_vector

__all__ = ["format_summary"]

#: Smoothness statements printed (the design record holds every one).
_MAX_LISTED = 8


def _fmt_vec(values, digits: int = 6) -> str:
    return fmt_vector(values, digits, "[]")


def _fmt_root(r: complex) -> str:
    if abs(r.imag) < 1e-12:
        return f"{r.real:.6g}"
    return f"{r.real:.6g}{'+' if r.imag >= 0 else '-'}{abs(r.imag):.6g}j"


def format_summary(res) -> str:
    """Summary of a :class:`~esiac_sym.DesignResult`: what was derived, chosen and checked."""
    s, lin, ch = res.system, res.linearization, res.linearization.checks
    rd = lin.relative_degree
    out = [f"model {s.name}: n = {s.n} states, p = {s.p} inputs, m = {s.m} outputs"]
    out.append("linearization (eqs. linear, linear_c):")
    fully = "fully linearizable" if lin.internal_dynamics_dim == 0 else \
        f"internal dynamics of dimension {lin.internal_dynamics_dim}"
    out.append(f"  relative degree {tuple(rd)}, sum {sum(rd)} (n = {s.n}): {fully}")
    out.append(f"  assumptions checked at {ch.n_samples} points of X (centre, corners, grid, "
               f"{ch.options.random_points} seeded random) with local search; zero_tol {ch.options.zero_tol:g} and "
               f"rank_tol {ch.options.rank_tol:g} (both relative)")
    for tests in ch.zero_tests:
        for t in tests:
            out.append(f"    {t}")
    smooth = getattr(ch, "smoothness", ())
    if smooth:
        out.append(f"  smoothness (Assumption 1): {len(smooth)} non-smooth operation(s) of f, g, h, none reached on X:")
        out.extend(f"    {t}" for t in smooth[:_MAX_LISTED])
        if len(smooth) > _MAX_LISTED:
            out.append(f"    ... and {len(smooth) - _MAX_LISTED} more (design.json lists them all)")
    for note in getattr(ch, "notes", ()):
        out.append(f"  note: {note}")
    rank = "nonsingular" if s.m == s.p else f"full row rank {s.m}"
    out.append(f"  decoupling matrix A ({s.m} x {s.p}): {rank} on X; smallest singular value "
               f"{ch.min_sigma:.4g}, worst condition number {ch.worst_condition:.4g} at x = "
               f"{_fmt_vec(ch.worst_condition_point, 4)}")
    if lin.internal_dynamics_dim:
        out.append(f"  WARNING: internal dynamics of dimension {lin.internal_dynamics_dim} are not controlled; "
                   "the paper's results assume sum(r_i) = n and their stability is not checked")
    extra = dict(ch.extra)
    if s.form is not None:
        how = "recursive inverse dynamics" if s.form.inverse_dynamics is not None else "A^-1 = M Abar^-1"
        out.append(f"  mechanical form: M nonsingular on X (worst condition number "
                   f"{extra.get('M_worst_condition_number', float('nan')):.4g}); the controller never inverts M "
                   f"({how})")
    if s.p > s.m:
        out.append("  p > m: the controller uses the right inverse A' (A A')^-1")
    out.append(f"gains ({res.gains.method}), eq. feedback; roots of each eq. error polynomial:")
    for name, k, roots in zip(s.output_names, res.gains.K, res.gains.roots):
        out.append(f"  {name}: K = {_fmt_vec(k)}  roots {', '.join(_fmt_root(r) for r in roots)}")
    c = res.certificate
    out.append(f"Lyapunov certificate (eq. lyap, At' P + P At = -I): eig(P) = {_fmt_vec(c.eigenvalues, 5)}, "
               f"residual {c.residual:.2e}")
    ctl = res.controller
    if ctl.case == "nominal":
        out.append("controller: nominal only (eq. norm), no uncertainty declared")
    else:
        sw = ctl.switching.to_dict()
        if not getattr(ctl, "switches", ctl.case != "case1"):
            sw_txt = "no switching term"
        elif sw["kind"] == "sign":
            sw_txt = "exact sign (paper; 0 at 0)"
        else:
            sw_txt = f"boundary layer {sw['kind']}(s/{sw['eps']:g}) (not the paper's law: see ISS bound)"
        out.append(f"robust ISS controller: {ctl.case} ({ctl.equation}); delta_hat: {ctl.n_params} parameter(s), "
                   f"structure {ctl.structure}; {sw_txt}; matrix norm Frobenius")
        out.append(f"  ISS bound on dV/dt (eq. general): {ctl.bound_text}")
    m = res.mes
    if m is None:
        out.append("MES: none")
    else:
        params = ", ".join(f"{k} = {_fmt_vec(v)}" for k, v in m.params)
        tf = f", t_f = {m.t_f:g}" if m.t_f is not None else ""
        out.append(f"MES: {m.equation} ({m.kind}); {params}{tf}; frequency conditions checked")
        avg = res.mes_averaged()
        signs = ", ".join(f"{name} = {v:.3g}" for name, v in avg.sign_factor)
        out.append(f"  averaged (mean step of parameter i per iteration = -c_i dJ/dDelta_i): "
                   f"c = {_fmt_vec(avg.gain, 3)} + {_fmt_vec(avg.gain_per_j, 3)} Jbar; {signs}")
        for w in res.warnings():
            out.append(f"  warning: {w}")
    out.append(f"cost (eq. cost): J = int_0^{res.cost.t_f:g} F(z) dt, F = {res.cost.description}")
    r = res.reference
    if r.kind == "symbolic":
        out.append(f"reference: symbolic yd(t) = {r.expression}, derivatives by CasADi")
    else:
        out.append("reference: supplied at run time")
    out.append(f"  yd layout ({r.size}): {', '.join(r.layout)}")
    for d in res.defaults_used:
        out.append(f"default used: {d}")
    return "\n".join(out)
