"""Robustness campaigns, step 5: what the records say.

Takes the campaign's spec and one record per sample (plain dicts, see :func:`campaign_statistics`); returns
the statistics, JSON-ready at full precision (the report rounds and renders them,
:mod:`esiac_sym.report.campaign`).

At iteration k the statistics are over the samples that completed iteration k
(a faulted run contributes the iterations before its fault), non-finite values
left out and counted. Final values are each record's ``final_J`` and
``final_error`` (its last iteration's when None). The pass rate carries a
Wilson score interval (:func:`wilson_interval`), each quantity's influence is a
Spearman rank correlation (:func:`spearman`).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np

from ...errors import DesignError
from ...numbers import ROUNDOFF_FLOOR

__all__ = ["campaign_statistics", "wilson_interval", "spearman", "nan_for_none", "PERCENTILES", "WORST_SAMPLES",
           "FAILURE_KINDS"]

#: The percentiles of the bands and of the final values.
PERCENTILES = (5, 50, 95)
#: Samples listed in the table of the worst samples.
WORST_SAMPLES = 5
#: Why a sample failed, in the order the worst samples are listed (faults and divergences first).
FAILURE_KINDS = ("fault", "divergence", "criterion")
_Z95 = 1.959963984540054
_RHO = ("final_J", "final_error", "passed")  # the final values each quantity is correlated with


def wilson_interval(passed: int, n: int, z: float = _Z95) -> Tuple[float, float]:
    """The Wilson score interval of a proportion ``passed / n`` (``z = 1.96``: 95 %).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = passed / n``,
    in [0, 1] (exactly 0 below ``passed == 0``, 1 above ``passed == n``); ``(0, 1)`` when ``n == 0``.

    Raises
    ------
    ValueError
        If ``passed`` is not in ``0 .. n``.
    """
    if not 0 <= passed <= n:
        raise DesignError(f"passed must be in 0 .. n = {n}, got {passed}")
    if n == 0:
        return 0.0, 1.0
    p, z2 = passed / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (0.0 if passed == 0 else max(0.0, centre - half)), (1.0 if passed == n else min(1.0, centre + half))


def _ranks(a: np.ndarray) -> np.ndarray:
    """Ranks 1 .. n, tied values sharing the mean of their ranks."""
    order = np.argsort(a, kind="mergesort")
    s = a[order]
    edges = np.flatnonzero(s[1:] != s[:-1]) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, a.size]
    r = np.empty(a.size)
    r[order] = np.repeat((starts + ends + 1) / 2.0, ends - starts)
    return r


def spearman(x, y) -> float:
    """Spearman's rank correlation of the finite pairs of ``x`` and ``y`` (average ranks for ties).

    NaN when fewer than 3 pairs are finite or either side is constant over them.
    """
    x, y = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    keep = np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 3:
        return math.nan
    rx, ry = _ranks(x[keep]), _ranks(y[keep])
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float(np.dot(rx, rx)) * float(np.dot(ry, ry)))
    return math.nan if den == 0.0 else max(-1.0, min(1.0, float(np.dot(rx, ry)) / den))


def nan_for_none(values) -> list:
    return [math.nan if v is None else v for v in values]


def _num(v) -> Optional[float]:
    """``v`` as a finite float, else None."""
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _final(rec: dict, key: str, series: str) -> Optional[float]:
    v = rec.get(key)
    if v is None and rec.get(series):
        v = rec[series][-1]
    return _num(v)


def _summary(values) -> Optional[dict]:
    """Percentiles, min, max and count of the finite ``values`` (None when there is none)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not v.size:
        return None
    out = {f"p{p}": float(q) for p, q in zip(PERCENTILES, np.percentile(v, PERCENTILES))}
    return {**out, "min": float(v.min()), "max": float(v.max()), "samples": int(v.size)}


def _bands(records: Sequence[dict], key: str, length: int) -> dict:
    """Per iteration k: the samples that completed it, the non-finite values left out, the percentiles."""
    out: dict = {"samples": [], "nonfinite": [], **{f"p{p}": [] for p in PERCENTILES}}
    for k in range(length):
        col = np.asarray([r[key][k] for r in records if len(r[key]) > k], dtype=float)
        fin = col[np.isfinite(col)]
        out["samples"].append(int(col.size))
        out["nonfinite"].append(int(col.size - fin.size))
        q = np.percentile(fin, PERCENTILES) if fin.size else [None] * len(PERCENTILES)
        for p, v in zip(PERCENTILES, q):
            out[f"p{p}"].append(None if v is None else float(v))
    return out


def _ratio(rec: dict) -> float:
    """final J / J_0; +inf without a finite final J (or J_0); 1 when both are at round-off level."""
    j0, jf = (_num(rec["J"][0]) if rec.get("J") else None), _final(rec, "final_J", "J")
    if j0 is None or jf is None:
        return math.inf
    if abs(j0) < ROUNDOFF_FLOOR:
        return 1.0 if abs(jf) < ROUNDOFF_FLOOR else math.inf
    return jf / j0


def _worst_key(rec: dict):
    kind = rec.get("failure") if not rec["passed"] else None
    rank = 2 if rec["passed"] else (1 if kind == "criterion" else 0)
    return rank, -_ratio(rec), rec["index"]


def _check(spec: dict, records: Sequence[dict]) -> None:
    idx = [r.get("index") for r in records]
    if idx != list(range(len(records))):
        raise DesignError(f"campaign {spec.get('name')!r}: the records must be sorted by index 0 .. "
                         f"{len(records) - 1}, each once; got indices {idx[:10]}{' ...' if len(idx) > 10 else ''}")
    for r in records:
        if any(q["name"] not in r.get("params", {}) for q in spec.get("quantities", [])):
            raise DesignError(f"campaign {spec.get('name')!r}: sample {r['index']} lacks a varied quantity; it has "
                             f"{sorted(r.get('params', {}))}")


def campaign_statistics(spec: dict, records: Sequence[dict]) -> dict:
    """All statistics of the campaign report, JSON-ready (plain floats, ints, lists; full precision).

    Parameters
    ----------
    spec : dict
        ``name``, ``model``, ``scenario``, ``samples``, ``seed``, ``iterations``, ``n_params``,
        ``quantities`` (``name``, ``distribution``, ``nominal``, ``unit``), ``threshold`` (or None),
        ``criteria``, ``command`` (re-runs the campaign), ``engine``.
    records : sequence of dict
        One per sample, sorted by ``index`` (0 .. N-1): ``params`` (one float per quantity),
        ``iterations``, the per-iteration ``J``, ``estimate_error`` and ``iss_worst``,
        ``iss_worst_margin``, ``converged_at``, ``final_error``, ``final_J``, ``passed``,
        ``failure`` (None, ``"fault"``, ``"divergence"`` or ``"criterion"``), ``fault`` and ``checks``.

    Returns
    -------
    dict
        ``samples``, ``passed``, ``pass_rate``, ``pass_rate_interval`` (95 % Wilson), ``failures`` (per
        kind), ``criteria`` (samples failing each, samples where it was not evaluated), ``bands`` (per
        iteration, of J and the estimate error: samples, non-finite values left out, percentiles),
        ``final`` (final J, J / J_0, estimate error, convergence iteration, worst ISS margin),
        ``worst`` (ordered as the report says), ``sensitivity`` (Spearman rho of each quantity with
        the final J, final error and pass; None for n/a; largest first) and ``per_sample``.

    Raises
    ------
    DesignError
        (a ``ValueError``) If the records are not indexed 0 .. N-1 in order, or one lacks a quantity of the spec.
    """
    _check(spec, records)
    n, est, qs = len(records), bool(spec.get("n_params")), spec.get("quantities", [])
    threshold = spec.get("threshold") if est else None
    passed = sum(bool(r["passed"]) for r in records)
    lo, hi = wilson_interval(passed, n)
    seen = list(dict.fromkeys(c["name"] for r in records for c in r.get("checks", [])))
    crit = [c for c in spec.get("criteria", []) if c in seen or not seen] + \
        [c for c in seen if c not in spec.get("criteria", [])]  # the spec's order, then what the checks name
    criteria = []
    for name in crit:
        res = [next((c["passed"] for c in r.get("checks", []) if c["name"] == name), None) for r in records]
        criteria.append({"name": name, "failed": res.count(False), "not_evaluated": res.count(None)})
    length = max((len(r["J"]) for r in records), default=0)
    final_J = [_final(r, "final_J", "J") for r in records]
    final_err = [_final(r, "final_error", "estimate_error") if est else None for r in records]
    conv = [r.get("converged_at") for r in records]
    final = {"J": _summary(final_J), "J_ratio": _summary([_ratio(r) for r in records]),
             "estimate_error": _summary(final_err) if est else None, "convergence": None, "iss_worst_margin": None}
    if threshold is not None:
        final["convergence"] = {"threshold": float(threshold), "converged": n - conv.count(None),
                                "never": conv.count(None),
                                "iteration": _summary([float(c) for c in conv if c is not None])}
    margins = [_num(r.get("iss_worst_margin")) for r in records]
    if any(m is not None for m in margins):
        violated = sum(m is not None and m < -ROUNDOFF_FLOOR for m in margins)
        final["iss_worst_margin"] = {**_summary(margins), "violated": violated}
    worst = []
    for r in sorted(records, key=_worst_key)[:WORST_SAMPLES]:
        ratio = _ratio(r)
        worst.append({"index": r["index"], "passed": bool(r["passed"]), "failure": r.get("failure"),
                      "fault": r.get("fault"), "iterations": int(r["iterations"]),
                      "params": {q["name"]: float(r["params"][q["name"]]) for q in qs},
                      "J_0": _num(r["J"][0]) if r["J"] else None, "final_J": _final(r, "final_J", "J"),
                      "J_ratio": None if math.isinf(ratio) else ratio,
                      "final_error": _final(r, "final_error", "estimate_error") if est else None,
                      "failed_checks": [c for c in r.get("checks", []) if c["passed"] is False],
                      "command": f"{spec['command']} --sample {r['index']}"})
    sens = []
    for i, q in enumerate(qs):
        x = [float(r["params"][q["name"]]) for r in records]
        rho = [spearman(x, nan_for_none(y)) for y in (final_J, final_err, [float(r["passed"]) for r in records])]
        sens.append((-max([abs(v) for v in rho if not math.isnan(v)], default=-1.0), i,
                     {"quantity": q["name"], **{k: None if math.isnan(v) else v for k, v in zip(_RHO, rho)}}))
    per = [{"index": r["index"], "passed": bool(r["passed"]), "failure": r.get("failure"),
            "params": {q["name"]: float(r["params"][q["name"]]) for q in qs}, "iterations": int(r["iterations"]),
            "final_J": fj, "final_error": fe, "converged_at": c, "iss_worst_margin": m}
           for r, fj, fe, c, m in zip(records, final_J, final_err, conv, margins)]
    return {"samples": n, "passed": passed, "pass_rate": passed / n if n else None, "confidence": 0.95,
            "pass_rate_interval": [lo, hi], "criteria": criteria,
            "failures": {k: sum(not r["passed"] and r.get("failure") == k for r in records) for k in FAILURE_KINDS},
            "bands": {"iteration": list(range(length)), "J": _bands(records, "J", length),
                      "estimate_error": _bands(records, "estimate_error", length) if est else None},
            "final": final, "worst": worst, "sensitivity": [e[2] for e in sorted(sens)], "per_sample": per}
