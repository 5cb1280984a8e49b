"""``report.md``: the human-readable verification report (deterministic; run times are in ``timing.json``).

The design (signals with units, the control law and its switching term,
gains, Lyapunov certificate, MES and cost as tables), the summary, how each
scenario is integrated and why (:mod:`~esiac_sym.report.describe`), then per
scenario the plant, ``x0``, the measured figures, the pass/fail criteria, the
probes and the software-in-the-loop deviation; last the table "paper claims
vs. measured" (Sec. 5). Numbers carry 4 significant digits, round-off-level
quantities read ``"< 1e-12"`` (:mod:`~esiac_sym.report.tables`).
"""

from __future__ import annotations

import math
from typing import List

import numpy as np

from ..numbers import ROUNDOFF_FLOOR, fmt, fmt_equals, fmt_percent, fmt_roundoff, fmt_vector, fmt_zero
from ..verify.plants.mujoco import CHECK_STATES
from ..verify.plants.model_plant import DIFFERENCE_STATES
from .describe import (casadi_plant, exact_sign, has_switching, integration_lines, integrator_short, law_text,
    parameter_labels, switching_text, unit_label)
from .record import ROUNDING, centre_errors, estimate_centres
from .tables import (COST_WINDOW, claims_rows, cost_change, limit_exceedance, summary_table, verdict)

__all__ = ["report_markdown"]


def md_table(header, rows) -> List[str]:
    def esc(s) -> str:
        return str(s).replace("|", "\\|").replace("\n", " ")

    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return out


def _root(r: complex) -> str:
    if abs(r.imag) <= 1e-12 * max(1.0, abs(r)):
        return fmt(r.real)
    return f"{fmt(r.real)} {'+' if r.imag >= 0 else '-'} {fmt(abs(r.imag))}j"


def _signals(s) -> List[str]:
    lim = s.input_limits

    def one(name, unit, j=None):
        txt = unit_label(name, unit)
        if lim is not None and j is not None:
            lo, up = lim[0][j], lim[1][j]
            if math.isfinite(lo) or math.isfinite(up):
                txt += f" limited to [{fmt(lo)}, {fmt(up)}]"
        return txt

    return [f"- states ({s.n}): " + ", ".join(one(n, u) for n, u in zip(s.state_names, s.state_units)),
            f"- inputs ({s.p}): " + ", ".join(one(n, s.input_units[j], j) for j, n in enumerate(s.input_names))
            + ("" if lim is not None else " (no actuator limits given)"),
            f"- outputs ({s.m}): " + ", ".join(one(n, u) for n, u in zip(s.output_names, s.output_units))
            + f"; time in {s.time_unit or '(no unit)'}"]


def _controller_lines(res) -> List[str]:
    c = res.controller
    out = [f"- control law: {law_text(c)}",
           f"- switching term: {switching_text(c)}",
           f"- ISS bound on dV/dt (eq. general): {c.bound_text}"]
    if c.n_params:
        out.append(f"- estimated: delta_hat, {c.n_params} parameter(s), structure {c.structure}; matrix norm "
                   "Frobenius")
    return out


def _gains_table(res) -> List[str]:
    s, g = res.system, res.gains
    rd = res.linearization.relative_degree
    rows = [[s.output_names[i], str(rd[i]), ", ".join(fmt(k) for k in g.K[i]), ", ".join(_root(r) for r in g.roots[i])]
            for i in range(s.m)]
    return [f"Gains of eq. feedback (method: {g.method}) and the roots of each error polynomial "
            "s^r + K_r s^(r-1) + ... + K_1 (eq. error):", ""] + md_table(["output", "r", "K_1 .. K_r", "roots"], rows)


def _mes_table(res) -> List[str]:
    mes = res.mes
    if mes is None:
        return ["MES: none."]
    tu = res.system.time_unit
    labels = parameter_labels(res.controller, res.system.output_names, res.system.parameters)
    names = [k for k, v in mes.params if len(v) == mes.n_params and k != "Gamma0"]
    shared = [(k, v) for k, v in mes.params if k not in names]
    head = ["parameter"] + [f"{k} [rad/{tu}]" if k == "omega" and tu else k for k in names] + ["initial delta_hat"]
    rows = [[labels[i]] + [fmt(dict(mes.params)[k][i]) for k in names] + [fmt(mes.initial_delta_hat[i])]
            for i in range(mes.n_params)]
    bounds = getattr(mes, "bounds", None)
    if bounds is not None:
        head += ["lo", "hi"]
        for i, r in enumerate(rows):
            r += [fmt(bounds[0][i]), fmt(bounds[1][i])]
    tf = "" if mes.t_f is None else f", one update per cycle of t_f = {fmt(mes.t_f)}{' ' + tu if tu else ''}"
    out = [f"MES: {mes.equation}; {mes.kind}, variant `{mes.variant}`{tf}:", ""] + md_table(head, rows)
    if shared:
        out += ["", "; ".join(f"{k} = {', '.join(fmt(x) for x in v)}" for k, v in shared)]
    return out


def _design_lines(res) -> List[str]:
    cert, cost = res.certificate, res.cost
    tu = res.system.time_unit
    L = ["## Design", "", f"Model `{res.system.name}`: n = {res.system.n} states, p = {res.system.p} inputs, "
         f"m = {res.system.m} outputs, relative degree {tuple(res.linearization.relative_degree)}.", ""]
    L += _signals(res.system) + [""]
    L += _controller_lines(res) + [""]
    L += _gains_table(res) + [""]
    L += md_table(["Lyapunov certificate (eq. lyap)", "value"], [
        ["P eigenvalues", ", ".join(fmt(e) for e in cert.eigenvalues)],
        ["residual max abs(At' P + P At + I)", fmt_roundoff(cert.residual)]]) + [""]
    L += _mes_table(res) + [""]
    L += [f"Cost (eq. cost): J = int_0^t_f F(z) dt, F = {cost.description}, t_f = {fmt(cost.t_f)}"
          f"{' ' + tu if tu else ''}.", ""]
    for d in res.defaults_used:
        L.append(f"- default used: {d}")
    if res.defaults_used:
        L.append("")
    return L


def _variant_lines(rep, base) -> List[str]:
    """What a design variant changes, in the words of the Design section."""
    d, sc = rep.design, rep.scenario
    out = [f"**Design variant:** {', '.join(f'{k} = {v!r}' for k, v in sc.variant.items())}.", ""]
    c0, c = base.controller, d.controller
    if (c.case, c.switching.to_dict()) != (c0.case, c0.switching.to_dict()):
        out += [f"- control law: {law_text(c)}", f"- switching term: {switching_text(c)}",
                f"- ISS bound on dV/dt: {c.bound_text}"]
    if d.cost.description != base.cost.description:
        out.append(f"- cost: F = {d.cost.description}")
    if d.gains.K != base.gains.K:
        gains = [f"{n}: {', '.join(fmt(k) for k in K)}" for n, K in zip(d.system.output_names, d.gains.K)]
        out.append("- gains K: " + "; ".join(gains))
    if (d.mes is None) != (base.mes is None) or (d.mes is not None and d.mes.to_dict() != base.mes.to_dict()):
        out.append("- MES: " + ("none" if d.mes is None else
                                f"{d.mes.equation}, " + ", ".join(f"{k} = {fmt_vector(v)}" for k, v in d.mes.params)))
    return out + [""]


def _quantities(rep) -> List[str]:
    m, s = rep.metrics, rep.design.system
    rows = [["J (quadrature)", fmt_zero(m.J[0]), fmt_zero(m.J[-1]), fmt_zero(m.J.min()), fmt_zero(m.J.max())],
            ["J from samples (trapezoid)", fmt_zero(m.J_sampled[0]), fmt_zero(m.J_sampled[-1]), "", ""],
            [f"J change (mean of the last {min(COST_WINDOW, m.J.size)} vs J_0)", "",
             fmt_percent(cost_change(m)), "", ""]]
    if m.delta_hat.shape[1]:
        rows += [["delta_hat", fmt_vector(m.delta_hat[0]), fmt_vector(m.delta_hat[-1]), "", ""],
                 ["true Delta (cycle mean)", fmt_vector(m.delta_true[0]), fmt_vector(m.delta_true[-1]), "", ""],
                 ["|delta_hat - Delta|", fmt(m.estimate_error[0]), fmt(m.estimate_error[-1]),
                  fmt(m.estimate_error.min()), fmt(m.estimate_error.max())],
                 ["|delta_hat - Delta| change (last vs first)", "", fmt_percent(m.estimate_error_change_percent()),
                  "", ""]]
    if m.output_error is not None:
        e = np.max(np.abs(m.output_error), axis=2)  # N x m
        rows += [[f"max |{n} - {n}_d|" + (f" [{u}]" if u else ""), fmt(e[0, i]), fmt(e[-1, i]), "",
                  fmt(e[:, i].max())] for i, (n, u) in enumerate(zip(s.output_names, s.output_units))]
    else:
        rows.append(["max abs output error", fmt(m.max_output_error[0]), fmt(m.max_output_error[-1]), "", ""])
    rows.append(["RMS output error", fmt(m.rms_output_error[0]), fmt(m.rms_output_error[-1]), "", ""])
    if m.u is not None:
        um = np.max(np.abs(m.u), axis=2)  # N x p
        rows += [[f"max |{n}|" + (f" [{u}]" if u else ""), fmt(um[0, j]), fmt(um[-1, j]), "", fmt(um[:, j].max())]
                 for j, (n, u) in enumerate(zip(s.input_names, s.input_units))]
    rows += [["int |u|^2 (effort)", fmt(m.effort[0]), fmt(m.effort[-1]), "", ""],
             ["TV(u) per s (chattering)", fmt(m.u_total_variation[0]), fmt(m.u_total_variation[-1]), "",
              fmt(m.u_total_variation.max())]]
    if has_switching(rep.design.controller):
        rows.append(["sign changes of w per s", fmt(m.w_switch_rate[0]), fmt(m.w_switch_rate[-1]), "",
                     fmt(m.w_switch_rate.max())])
    rows.append(["worst ISS margin", fmt_zero(m.iss_worst_per_iteration[0]), fmt_zero(m.iss_worst_per_iteration[-1]),
                 fmt_zero(m.iss_worst_margin), ""])
    return md_table(["quantity", "first iteration", "last iteration", "min", "max"], rows)


def _limits_line(rep) -> List[str]:
    exceed = limit_exceedance(rep)
    if exceed is None:
        return []
    unit = dict(zip(rep.design.system.input_names, rep.design.system.input_units))
    parts = []
    for name, lo, up, frac, beyond in exceed:
        u = f" {unit[name]}" if unit[name] else ""
        rng = f"[{fmt(lo)}, {fmt(up)}]{u}"
        parts.append(f"{name} within {rng} at every sample" if frac == 0 else
                     f"{name} outside {rng} at {fmt(100 * frac)} % of the samples (up to {fmt(beyond)}{u} beyond)")
    return ["Actuator limits (drawn on the input figure; the controller does not saturate): " + "; ".join(parts)
            + ".", ""]


def _at_most(v) -> str:
    """``"at most 0.00023"`` or ``"less than 1e-12"``."""
    t = fmt_roundoff(v)
    return "less than " + t[2:] if t.startswith("<") else "at most " + t


def _sampled_text(sm, model: str) -> str:
    """The sampled run (the compiled runtime at T_s with a zero-order hold) in one paragraph."""
    r = sm.replay
    head = (f"Sampled run (as a target runs it): the compiled runtime `{model}_esiac_step` every T_s = {sm.T_s:g} "
            f"({sm.samples_per_cycle} samples per cycle, u held between samples; the plant by RK4, {sm.substeps} "
            f"step(s) per sample), computing J (trapezoid over the samples) and updating delta_hat itself; "
            f"{sm.iterations} iterations.")
    if sm.fault:
        head += f" **It stopped**: {sm.fault}."
    if r.get("cycles_compared"):
        ok = "within" if r["passed"] else "**outside**"
        head += (f" Against the design's CasADi functions on the recorded states ({r['cycles_compared']} cycles): "
                 f"u {fmt_roundoff(r['max_u_deviation'])}, J {fmt_roundoff(r['max_J_deviation'])} (relative), "
                 f"delta_hat {fmt_roundoff(r['max_delta_hat_deviation'])}, {ok} the SIL tolerance.")
    v = sm.versus_continuous
    if v:
        head += (f" The effect of sampling, against the continuous-time run: J differs by at most "
                 f"{fmt(100 * v['J_relative_difference_max'])} % "
                 f"(median {fmt(100 * v['J_relative_difference_median'])} %; "
                 f"iteration 0: {fmt_zero(v['J_continuous_first'])} continuous, "
                 f"{fmt_zero(v['J_sampled_first'])} sampled), "
                 f"delta_hat by at most {fmt_roundoff(v['delta_hat_difference_max'])}.")
    sat, rl = sm.limits.get("saturation_fraction", []), sm.limits.get("rate_limit_fraction", [])
    if any(sat) or any(rl):
        head += (f" Limits acted on {', '.join(fmt(100 * f) + ' %' for f in sat)} of the samples (saturation, per "
                 f"input) and {', '.join(fmt(100 * f) + ' %' for f in rl)} (rate limit).")
    codes = ", ".join(f"{k} {v}" for k, v in sorted(sm.status_counts.items()))
    return head + (f" Status codes: {codes}." if codes else "")


def _joined(values, unit: str = "") -> str:
    return ", ".join(fmt(v) for v in values) + (f" {unit}" if unit else "")


def _cause(c: dict) -> str:
    if c["kind"] == "model":
        other = "the CasADi runs' plant's" if c.get("reference") else "the design model's"
        return (f"the MuJoCo model's accelerations differ from {other} by up to "
                f"{fmt_roundoff(c['acceleration_difference'])} relative at {CHECK_STATES} states of the domain "
                "(a different model, gravity or passive joint forces)")
    return (f"{c['change']}: J differs by {fmt_roundoff(c['J_difference_max'])} "
            f"instead of {fmt_roundoff(c['before'])} (iterations 0 to {c['iterations'] - 1})")


def _mujoco_lines(rep, model: str) -> List[str]:
    """The MuJoCo run against the CasADi sampled run: its settings, the agreement in J, the measured causes."""
    mj, s = rep.mujoco, rep.design.system
    st = mj.setup
    tu = s.time_unit or ""
    aligned = st.integrator == "RK4" and mj.substeps == rep.sampled.substeps
    inj = {"stage": "at every RK4 stage (a control callback, mjcb_control), as the CasADi plant evaluates it",
           "step": "once per MuJoCo step (at its first stage, held over the others)", "none": ""}[mj.injection]
    align = ("the sampled run's scheme and step: aligned" if aligned else
             f"the sampled run has RK4 with {rep.sampled.substeps} steps: **not aligned**")
    L = [f"MuJoCo run (plant `{st.path}`, {st.format}): the compiled runtime "
         f"`{model}_esiac_step` of the sampled run every T_s = {fmt(mj.T_s)}{' ' + tu if tu else ''} on MuJoCo's "
         f"state, MuJoCo stepped by its {st.integrator} integrator at h = {fmt(st.timestep)}{' ' + tu if tu else ''} "
         f"({mj.substeps} steps per sample; {align}), u applied to the joints as generalized forces (qfrc_applied) "
         "and held between samples; every cycle restarts at x0 with MuJoCo's time at k t_f. "
         + (f"The uncertainty ({mj.uncertainty}) enters as the generalized force M(q) Delta f_v, M MuJoCo's mass "
            f"matrix (mj_mulM), {inj}." if mj.injection != "none" else
            f"No uncertainty is injected ({mj.uncertainty}): the model in the file is the true plant."), ""]
    lim = "; ".join("unlimited" if v is None else f"[{fmt(v[0])}, {fmt(v[1])}]" for v in st.limits)
    L += [f"- joints: {', '.join(st.joints)}, mapped {st.mapping}"
          + (f"; actuators of the file made forceless: {st.actuators}" if st.actuators else ""),
          f"- gravity: ({_joined(st.gravity)}) m/s^2, {st.gravity_source}"
          + (f" (residual {fmt_roundoff(st.gravity_residual)} relative)" if st.gravity_residual is not None else ""),
          f"- contact: {'on' if st.contact else 'off (mjDSBL_CONTACT)'}; geometry dropped (mesh files absent): "
          + (", ".join(st.dropped) if st.dropped else "none"),
          f"- read from the model, per joint: damping {_joined(st.damping)}, armature {_joined(st.armature)}, friction "
          f"loss {_joined(st.frictionloss)}, stiffness {_joined(st.stiffness)}: "
          + ("kept" if st.passive else "**zeroed** (MuJoCoPlant passive=False)"),
          f"- joint limits: {lim}: constraints " + ("on" if st.limits_on else "**off** (MuJoCoPlant limits=False)")
          + f"; MuJoCo had active constraints at {mj.constraint_steps} of its steps"
          + (f" (at most {mj.max_constraints})" if mj.constraint_steps else ""),
          f"- the model against the {casadi_plant(rep.scenario)} at {CHECK_STATES} states of the domain with random "
          f"torques: accelerations {fmt_roundoff(st.acceleration_difference)} relative, mass matrix "
          f"{fmt_roundoff(st.mass_matrix_difference)}", ""]
    rel = mj.J_relative_difference
    if mj.fault:
        L += [f"**The MuJoCo run stopped**: {mj.fault}.", ""]
    if rel.size:
        k = int(np.argmax(rel))
        at = f" (largest at iteration {k})" if rel.max() >= ROUNDOFF_FLOOR else ""  # below it, which one is noise
        verdict = ("**holds**" if mj.agrees else "**does not hold**")
        dd = np.linalg.norm(mj.delta_hat_mujoco - mj.delta_hat_casadi, axis=1) if mj.delta_hat_casadi.size else None
        states = ", ".join(f"{fmt_roundoff(v)} ({n})" for v, n in zip(mj.state_difference.max(axis=0), s.state_names))
        L += [f"Agreement: over {mj.iterations} iterations J of the MuJoCo run is within "
              f"{fmt_roundoff(rel.max())} relative of "
              f"the CasADi sampled run's{at}: the {fmt(mj.rtol)} relative agreement on J "
              f"{verdict}. delta_hat differs by at most {fmt_roundoff(dd.max()) if dd is not None else 'n/a'}; "
              f"the states by at most {states} over the cycles.", ""]
    o = mj.injection_other
    if o:
        L += [f"The uncertainty injected {'once per step' if o['injection'] == 'step' else 'at every stage'} "
              f"instead (measured, {o['iterations']} iterations): J differs from the CasADi run by up to "
              f"{fmt_roundoff(o['J_difference_max'])} and from this run by up to "
              f"{fmt_roundoff(o['J_difference_from_this_run_max'])} relative.", ""]
    if mj.measurements:
        L += [f"Measured, one change at a time on iterations 0 to {mj.measurements[0]['iterations'] - 1} (the "
              "largest relative J difference from the CasADi run):", ""]
        L += md_table(["change", "J difference", "before", "explains it"],
                       [[m["change"], fmt_roundoff(m["J_difference_max"]), fmt_roundoff(m["before"]),
                         "yes" if m["explains"] else "no"]
                        for m in mj.measurements]) + [""]
    causes = [_cause(c) for c in mj.causes]
    if not mj.agrees:
        L += ["Measured causes: " + ("; ".join(causes) if causes else
                                     "none of the changes above explains the difference") + ".", ""]
    elif causes:
        L += ["Noted: " + "; ".join(causes) + ".", ""]
    if rel.size:
        rows = []
        idx = list(range(mj.iterations)) if mj.iterations <= 20 else list(range(10)) + list(
            range(mj.iterations - 10, mj.iterations))
        centres = estimate_centres(rep)
        centre = None if centres is None else centres[1]
        true = np.asarray(rep.metrics.delta_true, dtype=float)
        for i in idx:
            row = [str(i), fmt(mj.J_casadi[i]), fmt(mj.J_mujoco[i]), fmt_roundoff(rel[i]),
                   fmt_roundoff(np.linalg.norm(mj.delta_hat_mujoco[i] - mj.delta_hat_casadi[i])) if
                   mj.delta_hat_casadi.size else "n/a",
                   fmt_roundoff(np.max(mj.state_difference[i]))]
            if centre is not None:
                row += [fmt_vector(centre[i]) if np.all(np.isfinite(centre[i])) else "clipped",
                        fmt(np.linalg.norm(centre[i] - true[i])) if np.all(np.isfinite(centre[i])) and
                        i < len(true) else "n/a"]
            rows.append(row)
        head = ["iteration", "J CasADi (sampled)", "J MuJoCo", "relative difference", "|delta_hat difference|",
                "max |x difference|"]
        if centre is not None:
            head += ["estimate's centre (MuJoCo, dither removed)", "|centre - Delta|"]
        L += md_table(head, rows) + [""]
    return L


def _sil_text(sil) -> str:
    ok = "within" if sil.passed else "**outside**"
    extra = (f" The compiled loop stopped: {sil.fault}." if sil.fault else "") + \
        (f" Note: {sil.note}." if sil.note else "")
    return (f"Software in the loop: the generated C (compiled by {sil.compiler} {' '.join(sil.flags)}, loaded "
            f"through casadi.external) against the design's CasADi functions, the same plant and integrator "
            f"({sil.integrator}) for both. Over {sil.iterations} iterations the largest deviation is "
            f"{fmt_roundoff(sil.max_state_deviation)} in the states, "
            f"{fmt_roundoff(sil.max_J_relative_deviation)} relative in J and "
            f"{fmt_roundoff(sil.max_delta_hat_deviation)} in delta_hat, {ok} the tolerance (rtol {sil.rtol:g}, atol "
            f"{sil.atol:g}); the symbolic twin differs from the scenario's own run by "
            f"{_at_most(sil.max_deviation_from_run)} in the states.{extra}")


def _probe_lines(rep) -> List[str]:
    L = []
    c = rep.design.controller
    if rep.landscape:
        L += ["Cost of one cycle (cycle 0) at chosen estimates, with the run's integrator and the refined one "
              "of the accuracy probe (a difference means the value is set by the integration"
              + (", e.g. the numerical chattering of a fixed step in sliding mode" if exact_sign(c) else "")
              + "):", ""]
        L += md_table(["delta_hat", "value", "J", "J (refined integrator)"],
                       [[lab, fmt_vector(d), fmt(J), fmt(Jr)] for lab, d, J, Jr in rep.landscape])
        L += [""]
    if rep.identifiable is not None:
        L += [f"Identifiability: u of {c.equation} depends on delta_hat only through ||Delta_hat||_F: "
              f"{'yes' if rep.identifiable[0] else 'no'} (max |u(d1) - u(d2)| {fmt_equals(rep.identifiable[1])} for "
              "two estimates of equal norm).", ""]
    if rep.accuracy:
        a = rep.accuracy
        if "J_relative_difference" in a:
            L += [f"Integration accuracy: against a reference run ({a.get('reference')}) on iterations "
                  f"{a.get('iterations')}: relative J difference {fmt_roundoff(a.get('J_relative_difference'))}, "
                  f"largest state difference {fmt_roundoff(a.get('X_max_abs_difference'))}.", ""]
        else:
            L += [f"Integration accuracy: no reference run ({a.get('reference')}"
                  + (f"; {a['detail']}" if a.get("detail") else "") + ").", ""]
        if (a.get("J_relative_difference") or 0) > 1e-3:
            L += ["**Accuracy warning:** J changes by more than 0.1 % when the integration is refined: in these "
                  "iterations the values are set by the integration"
                  + (" (with the exact sign, the numerical chattering of the fixed step in sliding mode)"
                     if exact_sign(c) else "") + ", not by the continuous-time loop.", ""]
    if rep.stall:
        st = rep.stall
        L += [f"Stall probe: one cycle by CVODES at the true parameters {fmt_vector(st['delta_hat'])} (the loop "
              f"slides): {st['outcome']}" + (f" ({st.get('message')})" if st.get("message") else "")
              + f", bounded by max_num_steps = {st['max_num_steps_per_sample']} per sample interval.", ""]
    return L


def _analysis_lines(rep) -> List[str]:
    """The estimator analysis (:mod:`esiac_sym.tuning.identifiability`): findings with numbers."""
    an = rep.analysis
    if an is None:
        return []
    mes = rep.design.mes
    L = [f"Estimator analysis (cost of one cycle as a function of a constant delta_hat; MES {mes.equation}, "
         + ", ".join(f"{k} = {fmt_vector(v)}" for k, v in mes.params) + (f", t_f = {fmt(mes.t_f)}" if mes.t_f else "")
         + "):", ""]
    L += [f"- {f}" for f in an.findings]
    if an.averaged is not None:
        L += [f"- averaged map: {an.averaged.derivation}"]
    if an.prediction is not None and rep.metrics.estimate_error.size:
        e = rep.metrics.estimate_error
        k = min(len(an.prediction), e.size) - 1
        ce = centre_errors(rep)
        if ce is None:
            L += [f"- predicted against simulated at iteration {k}: |e| {fmt(an.prediction[k])} (averaged map, to "
                  f"the minimizer of J) and |delta_hat - Delta| {fmt(e[k])} (simulated; it includes the dither)"]
        else:
            ratio = an.prediction[k] / ce[k] if ce[k] > 0 else math.inf
            L += [f"- predicted against simulated at iteration {k}: |e| {fmt(an.prediction[k])} (averaged map, to "
                  f"the minimizer of J), the estimate's centre |th - Delta| {fmt(ce[k])} (simulated, the dither "
                  f"removed: what the map predicts) and |delta_hat - Delta| {fmt(e[k])} (with the dither): the map "
                  f"predicts {fmt(ratio, 3)} times the simulated centre's error"]
    return L + [""]


def _scenario_lines(vr, rep, figures) -> List[str]:
    sim, m, cl = rep.simulation, rep.metrics, rep.simulation.closed_loop
    sc, s = rep.scenario, rep.design.system
    tu = f" {s.time_unit}" if s.time_unit else ""
    L = [f"## Scenario `{rep.name}` ({sc.kind})", ""]
    if sc.description:
        L += [sc.description, ""]
    if sc.variant:
        L += _variant_lines(rep, vr.design)
    L += [f"- x0 = {fmt_vector(cl.x0)} ({cl.x0_source}); {sc.iterations} iterations of t_f = {fmt(cl.t_f)}{tu}; "
          f"Delta(t) sees {'global time k t_f + tau' if sc.time == 'global' else 'per-cycle time tau'}",
          f"- uncertainty: {cl.injection}",
          f"- integrator: {integrator_short(rep)} (see Integration)",
          f"- samples per cycle: {sim.tau.size} (every {fmt(sim.tau[1] - sim.tau[0])}{tu})"]
    pl = getattr(rep, "plant", None)
    if pl is not None:
        by = (f"; f and g differ from the design model's by up to {fmt_roundoff(pl.difference)} relative at "
              f"{DIFFERENCE_STATES} states of the domain") if pl.difference and not pl.same_as_design else ""
        L += [f"- plant: {pl.description}{by}"]
    if sim.fault is not None:
        L += [f"- **fault**: {sim.fault}"]
    L += [""]
    if sim.iterations:
        L += _quantities(rep)
        L += ["", f"dV/dt of eq. general vs the chain rule through the simulated plant: largest relative "
                  f"difference {fmt_roundoff(m.vdot_consistency)}. Samples outside the model's domain: "
                  f"{fmt(100 * m.domain_exit_fraction)} %.", ""]
        if m.unmodelled_fraction is not None:
            L += [f"The true plant is the uncertainty: Delta b is its difference from the design model in the normal "
                  f"form (Lie derivatives along the plant), so dV/dt is the plant's. The declared structure models "
                  f"all but {fmt(100 * m.unmodelled_fraction)} % of it (the largest rest |Delta b - Delta_eff L| "
                  f"over the largest |Delta b|, Delta_eff its least-squares fit); the ISS bound takes that rest as a "
                  f"further input (+ 2 |w| |rest|).", ""]
        L += _limits_line(rep)
    L += ["Criteria (pass/fail):", ""]
    L += md_table(["criterion", "measured", "expected", "result"],
                   [[r.name, r.measured, r.expected, verdict(r.passed)] for r in rep.criteria])
    L += [""]
    L += _probe_lines(rep)
    L += _analysis_lines(rep)
    if rep.sil is not None:
        L += [_sil_text(rep.sil), ""]
    if rep.sampled is not None:
        L += [_sampled_text(rep.sampled, vr.model), ""]
    if getattr(rep, "mujoco", None) is not None:
        L += _mujoco_lines(rep, vr.model)
    elif getattr(rep, "plant", None) is not None and rep.plant.kind == "mujoco":
        L += ["The MuJoCo run did not run (no compiled C in the loop: --no-sil, or no sampled run).", ""]
    for fname in (figures or {}).get(rep.name, []):
        L += [f"![{fname}]({fname})", ""]
    return L


def report_markdown(vr, figures=None) -> str:
    """The human-readable report (deterministic; run times are in ``timing.json``)."""
    L = [f"# Verification report: {vr.model}", "",
         f"Result: **{'PASSED' if vr.passed else 'FAILED'}** ({sum(r.passed for r in vr.scenarios)} of "
         f"{len(vr.scenarios)} scenarios pass their criteria).", "",
         f"Numbers: {ROUNDING}. The library releases that made them are under `provenance` in report.json.", ""]
    L += _design_lines(vr.design)
    L += ["## Summary", "", "```", summary_table(vr), "```", "",
          f"J change: mean J of the last {COST_WINDOW} iterations (all when fewer) against J_0; |d^-d|: the "
          "estimate error |delta_hat - Delta| (last iteration, and its change from the first); min ISS margin: "
          "the smallest bound - dV/dt over all samples (>= 0: the certificate holds); sampled dJ: the largest "
          "relative difference in J between the sampled run of the compiled runtime and the continuous-time run "
          "(fault: the sampled loop diverged)."
          + (" MuJoCo dJ: the largest relative difference in J between the MuJoCo run and the sampled run "
             "(the plant a MuJoCo model)." if any(getattr(r, "mujoco", None) is not None for r in vr.scenarios)
             else ""), ""]
    L += ["## Integration", ""] + integration_lines(vr) + [""]
    for rep in vr.scenarios:
        L += _scenario_lines(vr, rep, figures)
    rows = claims_rows(vr)
    if rows:
        L += ["## Paper claims vs. measured", "",
              "One row per claim of Sec. 5 and scenario; 'reproduced' applies the stated check literally. "
              "Scenarios of kind faithful (the paper's set-up as stated) are named alone, the others with their "
              "kind.", ""]
        head = ["claim (paper)", "source", "scenario", "measured", "check", "reproduced", "reason / note"]
        if len(rows[0]) > len(head):
            head.append("tuned runs (same check)")
            L += ["The last column applies each claim's check to the scenarios that run a tuned estimator "
                  "(kind improvement, not the paper's numbers).", ""]
        L += md_table(head, rows)
        L += [""]
    return "\n".join(L) + "\n"
