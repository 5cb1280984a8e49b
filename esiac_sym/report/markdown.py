"""``report.md``: the human-readable verification report (deterministic; run times are in ``timing.json``).

Per scenario the plant, ``x0``, the integrator and why, the measured figures,
the pass/fail criteria, the probes and the software-in-the-loop deviation; then
the table "paper claims vs. measured" (Sec. 5).
"""

from __future__ import annotations

import json
from typing import List

from .tables import _claims_rows, _f, _vec, _verdict, summary_table

__all__ = ["report_markdown"]


def _md_table(header, rows) -> List[str]:
    esc = lambda s: str(s).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return out


def report_markdown(vr, figures=None) -> str:
    """The human-readable report (deterministic; run times are in ``timing.json``)."""
    res = vr.design
    c, mes = res.controller, res.mes
    L = [f"# Verification report: {vr.model}", "",
         f"Result: **{'PASSED' if vr.passed else 'FAILED'}** ({sum(r.passed for r in vr.scenarios)} of "
         f"{len(vr.scenarios)} scenarios pass their criteria).", "",
         "## Design", "",
         f"- controller: {c.equation} ({c.case}), switching {c.switching.to_dict()}, ISS bound {c.bound_text}",
         f"- MES: {'none' if mes is None else mes.equation + ' ' + json.dumps(mes.to_dict(), sort_keys=True)}",
         f"- cost: {res.cost.description}, t_f = {res.cost.t_f:g} s",
         f"- gains K = {[list(k) for k in res.gains.K]}, P eigenvalues {_vec(res.certificate.eigenvalues)}", "",
         "## Summary", "", "```", summary_table(vr), "```", ""]
    L += ["## Integration", "",
          "Each cycle is one call of a `casadi.integrator` built once per scenario. The robust term of eq. case2 "
          "with L = G is a gain of about |G|^2, so that loop is stiff (rho below: the largest spectral radius of the "
          "closed-loop Jacobian over x0 and the sampled domain); its exact sign has no derivative, so adaptive or "
          "implicit steps collapse once it slides (see each scenario's stall probe), and a fixed explicit step below "
          "the stability limit 2.785 / rho integrates it.", ""]
    L += _md_table(["scenario", "method", "step / tolerances", "rho [1/s]", "RK4 limit [s]", "why"], [
        [r.name, f"{r.simulation.integrator.method} ({r.simulation.integrator.plugin})",
         _f(r.simulation.integrator.step, ".3g") + " s" if r.simulation.integrator.step else
         f"rtol {r.scenario.integrator.rtol:g}, atol {r.scenario.integrator.atol:g}",
         _f(r.simulation.integrator.rho, ".4g"),
         _f(2.785 / r.simulation.integrator.rho, ".3g") if r.simulation.integrator.rho else "n/a",
         r.simulation.integrator.reason] for r in vr.scenarios])
    L += [""]
    for rep in vr.scenarios:
        sim, m, cl = rep.simulation, rep.metrics, rep.simulation.closed_loop
        sc = rep.scenario
        L += [f"## Scenario `{rep.name}` ({sc.kind})", ""]
        if sc.description:
            L += [sc.description, ""]
        if sc.variant:
            L += [f"**Design variant (not the paper's):** {', '.join(f'{k} = {v!r}' for k, v in sc.variant.items())}", ""]
        info = sim.integrator
        L += [f"- x0 = {_vec(cl.x0)} ({cl.x0_source}); {sc.iterations} iterations of t_f = {cl.t_f:g} s; "
              f"Delta(t) sees {'global time k t_f + tau' if sc.time == 'global' else 'per-cycle time tau'}",
              f"- uncertainty: {cl.injection}",
              f"- integrator: {info.method} (casadi '{info.plugin}', {dict(info.options)}"
              f"{', compiled to C' if info.jit else ''}): {info.reason}",
              f"- samples per cycle: {sim.tau.size} (every {sim.tau[1] - sim.tau[0]:.3g} s)"]
        if sim.fault is not None:
            L += [f"- **fault**: {sim.fault}"]
        L += [""]
        if sim.iterations:
            L += _md_table(["quantity", "first iteration", "last iteration", "min", "max"], [
                ["J (quadrature)", _f(m.J[0]), _f(m.J[-1]), _f(m.J.min()), _f(m.J.max())],
                ["J from samples (trapezoid)", _f(m.J_sampled[0]), _f(m.J_sampled[-1]), "", ""],
                ["delta_hat", _vec(m.delta_hat[0]), _vec(m.delta_hat[-1]), "", ""],
                ["true Delta (cycle mean)", _vec(m.delta_true[0]), _vec(m.delta_true[-1]), "", ""],
                ["|delta_hat - Delta|", _f(m.estimate_error[0]), _f(m.estimate_error[-1]),
                 _f(m.estimate_error.min()), _f(m.estimate_error.max())],
                ["max abs output error", _f(m.max_output_error[0]), _f(m.max_output_error[-1]), "", ""],
                ["RMS output error", _f(m.rms_output_error[0]), _f(m.rms_output_error[-1]), "", ""],
                ["int |u|^2 (effort)", _f(m.effort[0]), _f(m.effort[-1]), "", ""],
                ["max |u|", _f(m.u_max[0]), _f(m.u_max[-1]), "", _f(m.u_max.max())],
                ["TV(u) per s (chattering)", _f(m.u_total_variation[0]), _f(m.u_total_variation[-1]), "",
                 _f(m.u_total_variation.max())],
                ["sign changes of w per s", _f(m.w_switch_rate[0]), _f(m.w_switch_rate[-1]), "",
                 _f(m.w_switch_rate.max())],
                ["worst ISS margin", _f(m.iss_worst_per_iteration[0], ".3e"), _f(m.iss_worst_per_iteration[-1], ".3e"),
                 _f(m.iss_worst_margin, ".3e"), ""],
            ])
            L += ["", f"dV/dt of eq. general vs the chain rule through the simulated plant: largest relative "
                      f"difference {m.vdot_consistency:.2e}. Samples outside the model's domain: "
                      f"{100 * m.domain_exit_fraction:.3g} %.", ""]
        L += ["Criteria (pass/fail):", ""]
        L += _md_table(["criterion", "measured", "expected", "result"],
                       [[r.name, r.measured, r.expected, _verdict(r.passed)] for r in rep.criteria])
        L += [""]
        if rep.landscape:
            L += ["Cost of one cycle (cycle 0) at chosen estimates, with the run's integrator and the refined one "
                  "of the accuracy probe (a difference means the value is set by the integration, e.g. the "
                  "numerical chattering of a fixed step in sliding mode):", ""]
            L += _md_table(["delta_hat", "value", "J", "J (refined integrator)"],
                           [[lab, _vec(d), _f(J), _f(Jr)] for lab, d, J, Jr in rep.landscape])
            L += [""]
        if rep.identifiable is not None:
            L += [f"Identifiability: u depends on delta_hat only through ||Delta_hat||_F: "
                  f"{'yes' if rep.identifiable[0] else 'no'} (max |u(d1) - u(d2)| = {rep.identifiable[1]:.3g} for "
                  "two estimates of equal norm).", ""]
        if rep.accuracy:
            a = rep.accuracy
            L += [f"Integration accuracy: against a reference run ({a.get('reference')}) on iterations "
                  f"{a.get('iterations')}: relative J difference {_f(a.get('J_relative_difference'), '.2e')}, "
                  f"largest state difference {_f(a.get('X_max_abs_difference'), '.2e')}.", ""]
            if (a.get("J_relative_difference") or 0) > 1e-3:
                L += ["**Accuracy warning:** J changes by more than 0.1 % when the integration is refined: in these "
                      "iterations the values are set by the integration (with the exact sign, the numerical "
                      "chattering of the fixed step in sliding mode), not by the continuous-time loop.", ""]
        if rep.stall:
            st = rep.stall
            L += [f"Stall probe: one cycle by CVODES at the true parameters {_vec(st['delta_hat'])} (the loop "
                  f"slides): {st['outcome']}" + (f" ({st.get('message')})" if st.get("message") else "")
                  + f", bounded by max_num_steps = {st['max_num_steps_per_sample']} per sample interval.", ""]
        if rep.sil is not None:
            L += [rep.sil.markdown(), ""]
        for fname in (figures or {}).get(rep.name, []):
            L += [f"![{fname}]({fname})", ""]
    rows = _claims_rows(vr)
    if rows:
        L += ["## Paper claims vs. measured", "",
              "One row per claim of Sec. 5 and scenario; 'reproduced' applies the stated check literally. "
              "Faithful runs use the paper's parameters as stated; other kinds are labelled.", ""]
        L += _md_table(["claim (paper)", "source", "scenario", "measured", "check", "reproduced", "reason / note"], rows)
        L += [""]
    return "\n".join(L) + "\n"
