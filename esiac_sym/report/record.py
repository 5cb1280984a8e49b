"""The JSON records of a verification: ``report.json`` (deterministic) and ``timing.json`` (run times).

Takes a :class:`~esiac_sym.verify.run.VerificationResult`; returns dicts ready
for :func:`esiac_sym.artifacts.dumps_json`. ``report.json`` holds every
parameter, the initial state, the integrator and its tolerances and the
per-iteration series, so anyone can re-simulate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["report_record", "timing_record"]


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
