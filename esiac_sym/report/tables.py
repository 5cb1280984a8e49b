"""Text tables of a verification: the summary (one line per scenario) and "paper claims vs. measured".

Takes a :class:`~esiac_sym.verify.verification.VerificationResult`; returns plain text.
The number formats of the whole report stage live here: :data:`DIGITS`
significant digits for diagnostics (:func:`fmt`), ``"< 1e-12"`` for
round-off-level quantities (:func:`fmt_roundoff`), signed percentages (:func:`fmt_percent`).
The claims rows (with the reasons the measurements give for a claim that was
not reproduced) are shared with :mod:`esiac_sym.report.markdown`.
"""

from __future__ import annotations

import math
from typing import List, Optional

import numpy as np

from ..numbers import ROUNDOFF_FLOOR, TEXT_DIGITS, fmt, fmt_equals, fmt_percent, fmt_roundoff, fmt_vector, fmt_zero
from ..verify.scenario import CostBelow, EstimateError, InitialCost

__all__ = ["summary_table", "claims_table", "DIGITS", "COST_WINDOW", "cost_change", "verdict", "limit_exceedance",
           "claims_rows", "tuned_scenarios"]

#: Significant digits of the numbers in tables and text (``report.json`` keeps 6).
DIGITS = TEXT_DIGITS
#: Iterations averaged at the end of a run for the change of J (``ScenarioMetrics.cost_change_percent``).
COST_WINDOW = 10










def cost_change(m) -> Optional[float]:
    """``m.cost_change_percent(COST_WINDOW)``, None when J_0 is at round-off level (a ratio of noise)."""
    if m.J.size == 0 or abs(float(m.J[0])) < ROUNDOFF_FLOOR:
        return None
    return m.cost_change_percent(COST_WINDOW)








def verdict(p) -> str:
    return "n/a" if p is None else ("pass" if p else "FAIL")


def limit_exceedance(rep):
    """Per input with a finite limit: ``(name, lower, upper, fraction of samples outside, max beyond)``.

    None when the model gives no finite input limit (or ``u`` was not recorded).
    """
    s, u = rep.design.system, rep.metrics.u
    if s.input_limits is None or u is None:
        return None
    out = []
    for j, name in enumerate(s.input_names):
        lo, up = s.input_limits[0][j], s.input_limits[1][j]
        if not (math.isfinite(lo) or math.isfinite(up)):
            continue
        uj = np.asarray(u[:, j], dtype=float)
        beyond = np.maximum(uj - up, lo - uj) if uj.size else np.zeros(0)
        frac = float(np.mean(beyond > 0)) if beyond.size else 0.0
        out.append((name, lo, up, frac, float(max(0.0, np.max(beyond))) if beyond.size else 0.0))
    return out or None


def _row_values(rep):
    m, sim = rep.metrics, rep.simulation
    J = m.J
    return {
        "scenario": rep.name, "kind": rep.scenario.kind, "iterations": f"{sim.iterations}/{rep.scenario.iterations}",
        "J_first": fmt_zero(J[0]) if J.size else "n/a", "J_last": fmt_zero(J[-1]) if J.size else "n/a",
        "J_change": fmt_percent(cost_change(m)),
        "est_err": fmt(m.estimate_error[-1]) if m.estimate_error.size and m.delta_hat.shape[-1] else "n/a",
        "est_change": fmt_percent(m.estimate_error_change_percent()),
        "iss": fmt_zero(m.iss_worst_margin),
        "sil": "n/a" if rep.sil is None else fmt_roundoff(rep.sil.max_deviation),
        "sampled": "n/a" if rep.sampled is None else ("fault" if rep.sampled.fault else
                                                      fmt_percent(100 * rep.sampled.versus_continuous[
                                                          "J_relative_difference_max"])
                                                      if rep.sampled.versus_continuous else "n/a"),
        "method": sim.integrator.method, "result": "pass" if rep.passed else "FAIL",
        "mujoco": _mujoco_cell(getattr(rep, "mujoco", None)),
    }


def _mujoco_cell(mj) -> str:
    if mj is None:
        return "n/a"
    if mj.fault:
        return "fault"
    rel = mj.J_relative_difference
    return fmt_percent(100 * float(rel.max())) if rel.size else "n/a"


#: (key, header) of the summary columns; the legend under the table in report.md explains them.
SUMMARY_COLUMNS = (("scenario", "scenario"), ("kind", "kind"), ("iterations", "iter"), ("method", "method"),
                   ("J_first", "J first"), ("J_last", "J last"), ("J_change", "J change"),
                   ("est_err", "|d^-d| last"), ("est_change", "|d^-d| change"), ("iss", "min ISS margin"),
                   ("sil", "SIL max dev"), ("sampled", "sampled dJ"), ("result", "result"))


def _liner(widths):
    """A function joining one row of cells, padded to ``widths``."""
    def line(vals) -> str:
        return "  ".join(v.ljust(w) for v, w in zip(vals, widths)).rstrip()
    return line


def summary_table(vr) -> str:
    """One line per scenario: J first/last and its change, the estimate error and its change, ISS, SIL, result.

    ``J change`` is ``100 (mean J of the last 10 iterations - J_0) / J_0``,
    ``|d^-d| change`` the change of ``|delta_hat - Delta|`` from the first to
    the last iteration ("n/a" without estimated parameters).
    """
    cols = SUMMARY_COLUMNS
    if any(getattr(r, "mujoco", None) is not None for r in vr.scenarios):  # a column only where it says something
        cols = cols[:-1] + (("mujoco", "MuJoCo dJ"),) + cols[-1:]
    rows = [_row_values(r) for r in vr.scenarios]
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in cols]
    line = _liner(widths)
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
    rows = [[r[0], r[2], r[3], r[5]] for r in claims_rows(vr)]
    if not rows:
        return ""
    head = ["claim (paper)", "scenario", "measured", "reproduced"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    line = _liner(widths)
    return "\n".join([f"paper claims vs. measured ({vr.model}; reasons in report.md)", line(head),
                      line(["-" * w for w in widths])] + [line(r) for r in rows])


def _auto_reasons(vr, rep, claim, result) -> List[str]:
    """What the measurements say about a claim that was not reproduced (or only literally)."""
    why = []
    cl, m = rep.simulation.closed_loop, rep.metrics
    chk = claim.check
    if isinstance(chk, InitialCost) and not result.passed:
        why.append(f"J_0 depends on x0, which the paper does not state; here x0 = {fmt_vector(cl.x0)} ({cl.x0_source})")
    if isinstance(chk, CostBelow) and not result.passed and rep.landscape:
        at_true = [Jr if Jr is not None else J for lab, _, J, Jr in rep.landscape if lab.startswith("true")]
        if at_true and at_true[0] is not None and at_true[0] >= chk.value:
            src = "z(0) != 0 (x0 off the reference), which no estimate removes" \
                if not cl.x0_source.startswith("reference") else "the loop, not from the estimate"
            why.append(f"even at the true parameters one cycle costs J = {fmt(at_true[0])} >= {chk.value:g}: the "
                       f"floor comes from {src}")
    if isinstance(chk, CostBelow) and result.passed and m.J.size and m.J[0] < chk.value:
        why.append(f"J_0 = {fmt(m.J[0])} is already below {chk.value:g}: the claim holds literally, the decrease "
                   "it describes does not happen")
    if isinstance(chk, (EstimateError, CostBelow)) and not result.passed:
        if rep.identifiable and rep.identifiable[0]:
            why.append(f"u of {rep.design.controller.equation} depends on delta_hat only through ||Delta_hat||_F "
                       f"(two estimates of equal norm give the same u, max difference "
                       f"{fmt_equals(rep.identifiable[1])}): J cannot tell the parameters apart")
        if rep.landscape:
            vals = ", ".join(f"{lab} {fmt_vector(d, 3)}: J = {fmt(J)}"
                             + (f" ({fmt(Jr)} refined)" if Jr is not None else "")
                             for lab, d, J, Jr in rep.landscape)
            why.append(f"one cycle: {vals}")
        if isinstance(chk, EstimateError) and m.delta_hat.shape[0] > 1:
            moved = float(np.linalg.norm(m.delta_hat[-1] - m.delta_hat[0]))
            need = float(np.linalg.norm(m.delta_true[0] - m.delta_hat[0]))
            why.append(f"delta_hat moved {fmt(moved)} in {m.delta_hat.shape[0]} iterations of the {fmt(need)} to "
                       f"the true value: the MES update is proportional to J (J_0 = {fmt(m.J[0])})")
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


def _claim_label(rep) -> str:
    """A scenario in the claims table: its name, with its kind unless it runs the paper's set-up as stated."""
    return rep.name + ("" if rep.scenario.kind == "faithful" else f" ({rep.scenario.kind})")


def tuned_scenarios(vr) -> list:
    """The scenarios that run a tuned estimator: kind ``improvement`` with an ``mes`` in their ``variant``."""
    return [rep for rep in vr.scenarios if rep.scenario.kind == "improvement" and rep.scenario.variant
            and "mes" in rep.scenario.variant]


def claims_rows(vr):
    """One row per claim and scenario; with tuned runs, a last column: the same check on each of them."""
    rows = []
    tuned = tuned_scenarios(vr)
    for rep in vr.scenarios:
        for claim, r in rep.claims:
            note = "; ".join([claim.note] * bool(claim.note) + _auto_reasons(vr, rep, claim, r))
            row = [claim.text, claim.source, _claim_label(rep), r.measured, r.expected,
                   "yes" if r.passed else "no", note]
            if tuned:
                cells = []
                for t in tuned:
                    tr = claim.check.evaluate(t.metrics)
                    cells.append(f"{t.name}: {tr.measured} ({'yes' if tr.passed else 'no'})")
                row.append("; ".join(cells))
            rows.append(row)
    return rows
