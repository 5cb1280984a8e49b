"""Text tables of a verification: the summary (one line per scenario) and "paper claims vs. measured".

Takes a :class:`~esiac_sym.verify.run.VerificationResult`; returns plain text.
The claims rows (with the reasons the measurements give for a claim that was
not reproduced) are shared with :mod:`esiac_sym.report.markdown`.
"""

from __future__ import annotations

from typing import List

import numpy as np

from ..verify.scenario import CostBelow, EstimateError, InitialCost

__all__ = ["summary_table", "claims_table"]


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
