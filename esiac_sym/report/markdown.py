"""Report stage: the verification report of a design, ``reports/<name>/``.

* ``report.md``: per scenario the plant, ``x0``, the integrator and why, the
  measured figures, the pass/fail criteria, the probes and the software-in-the
  loop deviation; then the table "paper claims vs. measured" (Sec. 5);
* ``report.json``: every parameter, the initial state, the integrator and its
  tolerances, and the per-iteration series, so anyone can re-simulate. It is
  deterministic: run times are in ``timing.json``;
* PNG figures (matplotlib's Agg canvas, no pyplot state): the paper's figures,
  output 1 and its derivative against the reference (first and last
  iteration), ``J`` against iterations with a zoom, estimates against the true
  parameters, plus the ISS margin along the run.
"""

from __future__ import annotations

import json
import logging
import os
from typing import List

import numpy as np

from ..artifacts import dumps_json, write_folder
from ..verify.scenario import CostBelow, EstimateError, InitialCost

__all__ = ["claims_table", "summary_table", "report_record", "timing_record", "report_markdown", "write_figures", "write_report"]

_log = logging.getLogger(__name__)


def _f(v, fmt=".4g") -> str:
    if v is None:
        return "n/a"
    try:
        return format(float(v), fmt)
    except (TypeError, ValueError):
        return str(v)


def _vec(v, fmt=".4g") -> str:
    return "(" + ", ".join(_f(x, fmt) for x in np.asarray(v, dtype=float).ravel()) + ")"


def _verdict(p) -> str:
    return "n/a" if p is None else ("pass" if p else "FAIL")


def _row_values(rep):
    m, sim = rep.metrics, rep.simulation
    J = m.J
    return {
        "scenario": rep.name, "kind": rep.scenario.kind, "iterations": f"{sim.iterations}/{rep.scenario.iterations}",
        "J_first": _f(J[0]) if J.size else "n/a", "J_last": _f(J[-1]) if J.size else "n/a",
        "J_min": _f(J.min()) if J.size else "n/a",
        "est_err": _f(m.estimate_error[-1]) if m.estimate_error.size else "n/a",
        "iss": _f(m.iss_worst_margin, ".3e"),
        "sil": "n/a" if rep.sil is None else _f(rep.sil.max_deviation, ".2e"),
        "method": sim.integrator.method, "result": "pass" if rep.passed else "FAIL",
    }


def summary_table(vr) -> str:
    """One line per scenario: J first/last/min, final estimate error, worst ISS margin, SIL deviation, result."""
    cols = [("scenario", "scenario"), ("kind", "kind"), ("iterations", "iter"), ("method", "method"),
            ("J_first", "J first"), ("J_last", "J last"), ("J_min", "J min"), ("est_err", "|d^-d| last"),
            ("iss", "worst ISS margin"), ("sil", "SIL max dev"), ("result", "result")]
    rows = [_row_values(r) for r in vr.scenarios]
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in cols]
    line = lambda vals: "  ".join(v.ljust(w) for v, w in zip(vals, widths)).rstrip()  # noqa: E731
    out = [f"verification of {vr.model}: {'PASSED' if vr.passed else 'FAILED'}", line([h for _, h in cols]),
           line(["-" * w for w in widths])]
    out += [line([r[k] for k, _ in cols]) for r in rows]
    for rep in vr.scenarios:
        if rep.simulation.fault is not None:
            out.append(f"  {rep.name}: fault: {rep.simulation.fault}")
        for c in rep.criteria:
            if c.passed is False:
                out.append(f"  {rep.name}: failed: {c.name}: {c.measured} (expected {c.expected})")
    return "\n".join(out)


def claims_table(vr) -> str:
    """The "paper claims vs. measured" table as plain text (claim, scenario, measured, reproduced)."""
    rows = [[r[0], r[2], r[3], r[5]] for r in _claims_rows(vr)]
    if not rows:
        return ""
    head = ["claim (paper)", "scenario", "measured", "reproduced"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    line = lambda vals: "  ".join(v.ljust(w) for v, w in zip(vals, widths)).rstrip()  # noqa: E731
    return "\n".join([f"paper claims vs. measured ({vr.model}; reasons in report.md)", line(head),
                      line(["-" * w for w in widths])] + [line(r) for r in rows])


def _scenario_record(rep) -> dict:
    sim, m, cl = rep.simulation, rep.metrics, rep.simulation.closed_loop
    return {
        "scenario": rep.scenario.to_dict(),
        "design_variant": None if not rep.scenario.variant else rep.design.to_dict(),
        "x0": list(cl.x0), "x0_source": cl.x0_source, "t_f": cl.t_f, "uncertainty_injection": cl.injection,
        "samples_per_cycle": int(sim.tau.size),
        "integrator": sim.integrator.to_dict(),
        "iterations_completed": sim.iterations,
        "fault": None if sim.fault is None else sim.fault.to_dict(),
        "passed": rep.passed,
        "criteria": [c.to_dict() for c in rep.criteria],
        "claims": [{"claim": cl_.to_dict(), "result": r.to_dict()} for cl_, r in rep.claims],
        "iss": {"worst_margin": m.iss_worst_margin, "bound": rep.design.controller.bound_text,
                "vdot_general_vs_chain_rule_max_rel_difference": m.vdot_consistency},
        "domain_exit_fraction": m.domain_exit_fraction,
        "landscape_one_cycle": [{"delta_hat": list(d), "label": lab, "J": J, "J_refined_integrator": Jr}
                                for lab, d, J, Jr in rep.landscape],
        "identifiability": None if rep.identifiable is None else
        {"u_depends_on_delta_hat_only_through_norm": rep.identifiable[0], "max_u_difference": rep.identifiable[1]},
        "accuracy_probe": rep.accuracy,
        "stall_probe": None if rep.stall is None else {k: v for k, v in rep.stall.items() if k != "wall_s"},
        "sil": None if rep.sil is None else rep.sil.to_dict(),
        "per_iteration": m.per_iteration(),
        "mes_state_final": np.asarray(sim.mes_state[-1]).tolist() if len(sim.mes_state) else [],
        "delta_hat_next": np.asarray(sim.delta_hat_next).tolist(),
    }


def report_record(vr) -> dict:
    """The deterministic JSON record (no run times)."""
    return {"model": vr.model, "passed": vr.passed, "design": vr.design.to_dict(),
            "scenarios": [_scenario_record(r) for r in vr.scenarios], "timing": "see timing.json"}


def timing_record(vr) -> dict:
    """Run times (seconds), which vary run to run."""
    out = {}
    for r in vr.scenarios:
        t = dict(r.simulation.timing)
        if r.stall is not None:
            t["stall_probe_s"] = r.stall["wall_s"]
        if r.sil is not None:
            t.update({f"sil_{k}": v for k, v in r.sil.timing})
        out[r.name] = t
    return out


# ---------------------------------------------------------------------------------------------------- figures
def _figure(rows: int, cols: int = 1, size=(7.0, 5.0)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(rows * cols)]
    return fig, axes


def _save(fig, folder, name) -> str:
    fig.tight_layout()
    fig.savefig(os.path.join(folder, name), format="png", metadata={"Software": None})
    return name


def write_figures(rep, folder: str) -> List[str]:
    """The paper's figures for one scenario (PNG); returns the file names."""
    m, sim = rep.metrics, rep.simulation
    res = rep.design
    names = []
    N = sim.iterations
    if N == 0:
        return names
    tag = rep.name
    r1 = res.linearization.relative_degree[0]
    out_name = res.system.output_names[0]
    fig, axes = _figure(r1, 1, (7.0, 2.4 * r1 + 0.6))
    for k, ax in enumerate(axes):
        ax.plot(m.tau, m.xi_ref[0, k], "k--", label="reference")
        ax.plot(m.tau, m.xi[0, k], label="iteration 0")
        if N > 1:
            ax.plot(m.tau, m.xi[N - 1, k], label=f"iteration {N - 1}")
        ax.set_ylabel(out_name + "'" * k)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("tau [s] (time in the cycle)")
    axes[0].set_title(f"{tag}: obtained vs reference trajectories")
    names.append(_save(fig, folder, f"{tag}_tracking.png"))

    fig, axes = _figure(2, 1, (7.0, 5.5))
    k = np.arange(N)
    axes[0].plot(k, m.J, ".-")
    axes[0].set_title(f"{tag}: cost J vs iterations")
    start = min(N - 1, max(1, N // 5))
    axes[1].plot(k[start:], m.J[start:], ".-")
    axes[1].set_title(f"zoom: iterations {start} to {N - 1}")
    for ax in axes:
        ax.set_xlabel("iteration k")
        ax.set_ylabel("J")
        ax.grid(True, alpha=0.3)
    names.append(_save(fig, folder, f"{tag}_cost.png"))

    npar = m.delta_hat.shape[1]
    if npar:
        fig, axes = _figure(npar, 1, (7.0, 2.3 * npar + 0.6))
        for i, ax in enumerate(axes):
            ax.plot(k, m.delta_hat[:, i], ".-", label="estimate")
            ax.plot(k, m.delta_true[:, i], "k--", label="true (cycle mean)")
            ax.set_ylabel(f"Delta_{i + 1}")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_title(f"{tag}: estimates vs true parameters")
        axes[-1].set_xlabel("iteration k")
        names.append(_save(fig, folder, f"{tag}_estimates.png"))

    if m.iss_margin is not None and m.iss_margin.size:
        fig, axes = _figure(2, 1, (7.0, 5.5))
        axes[0].plot(k, m.iss_worst_per_iteration, ".-")
        axes[0].axhline(0.0, color="k", lw=0.8)
        axes[0].set_yscale("symlog", linthresh=1e-9)
        axes[0].set_xlabel("iteration k")
        axes[0].set_ylabel("min over tau of bound - dV/dt")
        axes[0].set_title(f"{tag}: ISS certificate margin ({res.controller.bound_text})")
        worst = int(np.argmin(m.iss_worst_per_iteration))
        axes[1].plot(m.tau, m.iss_margin[worst], label=f"iteration {worst} (worst)")
        axes[1].set_xlabel("tau [s]")
        axes[1].set_ylabel("bound - dV/dt")
        axes[1].set_yscale("symlog", linthresh=1e-9)
        axes[1].grid(True, alpha=0.3)
        axes[1].legend(loc="best", fontsize=8)
        names.append(_save(fig, folder, f"{tag}_iss.png"))
    return names


# ---------------------------------------------------------------------------------------------------- markdown
def _md_table(header, rows) -> List[str]:
    esc = lambda s: str(s).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return out


def _auto_reasons(vr, rep, claim, result) -> List[str]:
    """What the measurements say about a claim that was not reproduced (or only literally)."""
    why = []
    cl, m = rep.simulation.closed_loop, rep.metrics
    chk = claim.check
    if isinstance(chk, InitialCost) and not result.passed:
        why.append(f"J_0 depends on x0, which the paper does not state; here x0 = {_vec(cl.x0)} ({cl.x0_source})")
    if isinstance(chk, CostBelow) and not result.passed and rep.landscape:
        at_true = [Jr if Jr is not None else J for lab, _, J, Jr in rep.landscape if lab.startswith("true")]
        if at_true and at_true[0] is not None and at_true[0] >= chk.value:
            src = "z(0) != 0 (x0 off the reference), which no estimate removes" \
                if not cl.x0_source.startswith("reference") else "the loop, not from the estimate"
            why.append(f"even at the true parameters one cycle costs J = {_f(at_true[0])} >= {chk.value:g}: the "
                       f"floor comes from {src}")
    if isinstance(chk, CostBelow) and result.passed and m.J.size and m.J[0] < chk.value:
        why.append(f"J_0 = {_f(m.J[0])} is already below {chk.value:g}: the claim holds literally, the decrease "
                   "it describes does not happen")
    if isinstance(chk, (EstimateError, CostBelow)) and not result.passed:
        if rep.identifiable and rep.identifiable[0]:
            why.append("u of eq. case2 depends on delta_hat only through ||Delta_hat||_F (two estimates of equal "
                       f"norm give the same u to {rep.identifiable[1]:.1e}): J cannot tell the parameters apart")
        if rep.landscape:
            vals = ", ".join(f"{lab} {_vec(d, '.3g')}: J = {_f(J)}" + (f" ({_f(Jr)} refined)" if Jr is not None else "")
                             for lab, d, J, Jr in rep.landscape)
            why.append(f"one cycle: {vals}")
        if isinstance(chk, EstimateError) and m.delta_hat.shape[0] > 1:
            moved = float(np.linalg.norm(m.delta_hat[-1] - m.delta_hat[0]))
            need = float(np.linalg.norm(m.delta_true[0] - m.delta_hat[0]))
            why.append(f"delta_hat moved {moved:.3g} in {m.delta_hat.shape[0]} iterations of the {need:.3g} to the "
                       f"true value: the MES update is proportional to J (J_0 = {_f(m.J[0])})")
    others = []
    for o in vr.scenarios:
        if o is rep:
            continue
        for c2, r2 in o.claims:
            if c2.text == claim.text:
                others.append(f"{o.name} ({o.scenario.kind}): {r2.measured}, {'yes' if r2.passed else 'no'}")
    if others and not result.passed:
        why.append("other scenarios: " + "; ".join(others))
    return why


def _claims_rows(vr):
    rows = []
    for rep in vr.scenarios:
        for claim, r in rep.claims:
            note = "; ".join([claim.note] * bool(claim.note) + _auto_reasons(vr, rep, claim, r))
            label = rep.name + ("" if rep.scenario.kind == "faithful" else f" ({rep.scenario.kind})")
            rows.append([claim.text, claim.source, label, r.measured, r.expected,
                         "yes" if r.passed else "no", note])
    return rows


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


def write_report(vr, out_dir: str) -> str:
    """Write ``report.md``, ``report.json``, ``timing.json`` and the figures into ``out_dir`` (atomically)."""
    def fill(tmp: str) -> None:
        figs = {}
        for rep in vr.scenarios:
            try:
                figs[rep.name] = write_figures(rep, tmp)
            except ImportError:  # pragma: no cover - matplotlib is a dependency
                _log.warning("matplotlib is not installed: no figures")
                figs[rep.name] = []
        with open(os.path.join(tmp, "report.md"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(report_markdown(vr, figs))
        with open(os.path.join(tmp, "report.json"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(report_record(vr)))
        with open(os.path.join(tmp, "timing.json"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(timing_record(vr)))

    target = write_folder(out_dir, fill)
    _log.info("wrote %s", target)
    return target
