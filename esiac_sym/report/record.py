"""The JSON records of a verification: ``report.json`` (deterministic) and ``timing.json`` (run times).

Takes a :class:`~esiac_sym.verify.verification.VerificationResult`; returns dicts ready
for :func:`esiac_sym.artifacts.dumps_json`. ``report.json`` holds every
parameter, the initial state, the integrator and its tolerances and the
per-iteration series, so anyone can re-simulate.

Reproducible on any CPU: every float is rounded to
:data:`~esiac_sym.numbers.DIAGNOSTIC_DIGITS` significant digits
(:func:`~esiac_sym.numbers.round_sig`); quantities at round-off level (the
SIL deviations, the ``dV/dt`` consistency, residuals, the probes' differences)
go through :func:`~esiac_sym.numbers.roundoff` (``"< 1e-12"`` below
:data:`~esiac_sym.numbers.ROUNDOFF_FLOOR`, the decade above them below
:data:`~esiac_sym.numbers.ROUNDOFF_CEILING`), and so do the ISS margins (to
6 digits), whose sign is noise when the bound is tight. Run times are only in ``timing.json``.
"""

from __future__ import annotations

import math

import numpy as np

from ..artifacts import provenance
from ..numbers import DIAGNOSTIC_DIGITS, PCT_FLOOR, ROUNDOFF_CEILING, ROUNDOFF_FLOOR, round_sig, roundoff
from ..synthesis.estimator.mes import estimate_centre
from .describe import has_switching
from .tables import COST_WINDOW, cost_change, limit_exceedance

__all__ = ["report_record", "timing_record", "ROUNDING", "ROUNDOFF_KEYS"]

#: The rounding of the files, stated once in each.
ROUNDING = (f"floats rounded to {DIAGNOSTIC_DIGITS} significant digits in report.json (4 in report.md); "
            f"round-off-level quantities below {ROUNDOFF_FLOOR:g} are written \"< {ROUNDOFF_FLOOR:g}\"; "
            "run times only in timing.json")

#: Keys whose values may be at round-off level: ``(significant digits kept above the floor, floor)``.
ROUNDOFF_KEYS = {
    **{k: (2, ROUNDOFF_FLOOR) for k in (
        "vdot_general_vs_chain_rule_max_rel_difference", "residual_max_abs", "max_deviation", "max_state_deviation",
        "max_J_relative_deviation", "max_delta_hat_deviation", "max_u_deviation", "max_J_deviation",
        "max_deviation_from_run", "max_u_difference",
        "J_relative_difference", "X_max_abs_difference",
        # the MuJoCo run against the sampled run (verify.mujoco_run) and the model check (verify.mujoco_plant)
        "J_difference_per_iteration", "J_difference_max", "J_difference_from_this_run_max", "before",
        "delta_hat_difference_per_iteration", "state_difference_per_iteration", "state_difference_max",
        "acceleration_difference", "mass_matrix_difference", "gravity_residual")},
    "worst_margin": (DIAGNOSTIC_DIGITS, ROUNDOFF_FLOOR), "iss_worst_margin": (DIAGNOSTIC_DIGITS, ROUNDOFF_FLOOR),
    "cost_change_percent": (DIAGNOSTIC_DIGITS, PCT_FLOOR),
    "estimate_error_change_percent": (DIAGNOSTIC_DIGITS, PCT_FLOOR),
}


def _clean(value, key=None):
    """JSON-ready ``value``: numpy types to Python, floats rounded (round-off keys by :func:`roundoff`)."""
    if isinstance(value, dict):
        return {k: _clean(v, k) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v, key) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist(), key)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if key in ROUNDOFF_KEYS and math.isfinite(v):
            digits, floor = ROUNDOFF_KEYS[key]
            return roundoff(v, floor=floor, digits=digits, ceiling=ROUNDOFF_CEILING if digits == 2 else None)
        return round_sig(v)
    return value


def _design_record(res) -> dict:
    """``DesignResult.to_dict()``, with ``robust.switching`` None when the law has no switching term.

    (The controller keeps a default ``Sign()`` it never applies for Case 1 and the nominal law; the
    report names the term the law has, as its text does.)
    """
    d = res.to_dict()
    if not has_switching(res.controller) and isinstance(d.get("robust"), dict):
        d["robust"] = dict(d["robust"], switching=None)
    return d


def _scenario_record(rep) -> dict:
    sim, m, cl = rep.simulation, rep.metrics, rep.simulation.closed_loop
    exceed = limit_exceedance(rep)
    out = {
        "scenario": rep.scenario.to_dict(),
        "design_variant": None if not rep.scenario.variant else _design_record(rep.design),
        "x0": list(cl.x0), "x0_source": cl.x0_source, "t_f": cl.t_f, "uncertainty_injection": cl.injection,
        "samples_per_cycle": int(sim.tau.size),
        "integrator": sim.integrator.to_dict(),
        "iterations_completed": sim.iterations,
        "fault": None if sim.fault is None else sim.fault.to_dict(),
        "passed": rep.passed,
        "criteria": [c.to_dict() for c in rep.criteria],
        "claims": [{"claim": cl_.to_dict(), "result": r.to_dict()} for cl_, r in rep.claims],
        "iss": {"worst_margin": m.iss_worst_margin, "bound": rep.design.controller.bound_text,
                "vdot_general_vs_chain_rule_max_rel_difference": m.vdot_consistency,
                **({} if m.unmodelled_fraction is None else
                   {"delta_b": "the true plant's difference from the design model, in the normal form",
                    "unmodelled_fraction": m.unmodelled_fraction})},
        "cost_change_percent": cost_change(m), "cost_change_window": COST_WINDOW,
        "estimate_error_change_percent": m.estimate_error_change_percent(),
        "input_limits_exceeded": None if exceed is None else
        [{"input": name, "fraction_of_samples": frac, "max_beyond": beyond} for name, _, _, frac, beyond in exceed],
        "domain_exit_fraction": m.domain_exit_fraction,
        "landscape_one_cycle": [{"delta_hat": list(d), "label": lab, "J": J, "J_refined_integrator": Jr}
                                for lab, d, J, Jr in rep.landscape],
        "identifiability": None if rep.identifiable is None else
        {"u_depends_on_delta_hat_only_through_norm": rep.identifiable[0], "max_u_difference": rep.identifiable[1]},
        "mes": None if rep.design.mes is None else rep.design.mes.to_dict(),
        "estimator_analysis": None if rep.analysis is None else rep.analysis.to_dict(),
        "accuracy_probe": rep.accuracy,
        "stall_probe": None if rep.stall is None else {k: v for k, v in rep.stall.items() if k != "wall_s"},
        "sil": None if rep.sil is None else rep.sil.to_dict(),
        "sampled": None if rep.sampled is None else rep.sampled.to_dict(),
        "per_iteration": m.per_iteration(),
        "mes_state_final": np.asarray(sim.mes_state[-1]).tolist() if len(sim.mes_state) else [],
        "delta_hat_next": np.asarray(sim.delta_hat_next).tolist(),
    }
    if rep.plant is not None:  # only when the scenario has a plant of its own (records of the others unchanged)
        out["plant"] = rep.plant.to_dict()
    if rep.mujoco is not None:
        out["mujoco"] = rep.mujoco.to_dict()
    centre = estimate_centres(rep)
    if centre is not None:  # the filtered and Newton ES: the estimate without its dither, beside the dithered one
        out["per_iteration"]["delta_hat_centre"] = _rows(centre[0])
        if rep.mujoco is not None:
            out["mujoco"]["delta_hat_centre_mujoco"] = _rows(centre[1])
    return out


def estimate_centres(rep):
    """``(casadi, mujoco)``: the estimate's centre per iteration (the dither removed, the estimator's ``th``) in
    the CasADi run (from its state) and in the MuJoCo run (from its estimates; None without one); None for an
    estimator without a separable dither (:func:`~esiac_sym.synthesis.estimator.mes.estimate_centre`)."""
    mes = rep.design.mes
    if mes is None or estimate_centre(mes, np.zeros((0, mes.n_params))) is None:
        return None
    sim = rep.simulation
    casadi = np.asarray(sim.mes_state, dtype=float)[:sim.iterations, :mes.n_params]
    mj = None if rep.mujoco is None else estimate_centre(mes, rep.mujoco.delta_hat_mujoco)
    return casadi, mj


def centre_errors(rep):
    """``|centre_k - Delta_k|`` per iteration of the CasADi run (the analysis' error, dither removed), or None
    (:func:`estimate_centres`)."""
    centres = estimate_centres(rep)
    if centres is None:
        return None
    return np.linalg.norm(centres[0] - np.asarray(rep.metrics.delta_true, dtype=float)[:len(centres[0])], axis=1)


def _rows(a) -> list:
    """Rows of floats, None where NaN (JSON has no NaN)."""
    return [[None if not math.isfinite(float(v)) else float(v) for v in row] for row in np.atleast_2d(a)]


def report_record(vr) -> dict:
    """The deterministic JSON record (no run times; floats rounded, see the module docstring)."""
    return _clean({"model": vr.model, "passed": vr.passed, "rounding": ROUNDING, "design": _design_record(vr.design),
                   "scenarios": [_scenario_record(r) for r in vr.scenarios], "timing": "see timing.json",
                   "provenance": provenance()})


def timing_record(vr) -> dict:
    """Run times (seconds), which vary run to run."""
    out = {}
    for r in vr.scenarios:
        t = dict(r.simulation.timing)
        if r.stall is not None:
            t["stall_probe_s"] = r.stall["wall_s"]
        if r.sil is not None:
            t.update({f"sil_{k}": v for k, v in r.sil.timing})
        if r.sampled is not None:
            t.update({f"sampled_{k}": v for k, v in r.sampled.timing})
        if r.mujoco is not None:
            t.update({f"mujoco_{k}": v for k, v in r.mujoco.timing})
        out[r.name] = t
    return out
