"""The report of a robustness campaign: one scenario run on N random samples of the plant.

Takes the campaign's spec and one record per sample (plain dicts, see
:func:`esiac_sym.verify.campaigns.statistics.campaign_statistics`, which computes
what they say); returns the report's files, not written (:func:`campaign_files`):
``report.md``, ``report.json`` (spec and statistics, rounded by
:func:`esiac_sym.numbers.round_sig`; it lists the files, so it can mark the
folder), ``bands.png``, ``histograms.png`` and ``sensitivity.png``.
"""

from __future__ import annotations

import io
import math
from typing import Dict, List, Optional, Sequence, Union

import numpy as np

from ..artifacts import dumps_json, provenance
from ..numbers import DIAGNOSTIC_DIGITS, ROUNDOFF_FLOOR, fmt, fmt_zero, round_sig
from .describe import unit_label
from .figures import RC, new_figure, iteration_axis
from ..verify.campaigns.statistics import (FAILURE_KINDS, PERCENTILES, campaign_statistics,
                                           nan_for_none)
from .markdown import md_table

__all__ = ["campaign_files", "sample_files", "TABLE_ITERATIONS"]

#: Iterations shown in the table of the bands (those that exist, and the last).
TABLE_ITERATIONS = (0, 1, 5, 10, 20, 50)
_PASS, _FAIL = "C0", "C3"
_DIGITS_TEXT = f"4 significant digits here, {DIAGNOSTIC_DIGITS} in report.json"


# ---------------------------------------------------------------------------------------------------- figures

def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _positive_decades(values) -> bool:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and float(v.min()) > 0 and float(v.max()) / float(v.min()) >= 10.0


def _band_panel(ax, k, band, label: str, log: bool, n: int) -> None:
    lo, mid, hi = (np.array(nan_for_none(band[f"p{p}"])) for p in PERCENTILES)
    ax.fill_between(k, lo, hi, color=_PASS, alpha=0.25, lw=0,
                    label=f"{PERCENTILES[0]}-{PERCENTILES[2]} % of the samples that completed the iteration")
    ax.plot(k, mid, ".-" if k.size <= 30 else "-", color=_PASS, label="median")
    fewer = [i for i, s in enumerate(band["samples"]) if s < n]
    if fewer:
        ax.axvline(fewer[0], color="0.4", ls=":", lw=1.0, label=f"from iteration {fewer[0]}: fewer than {n} samples")
    if log and np.all(lo[np.isfinite(lo)] > 0):
        ax.set_yscale("log")
    ax.set_ylabel(label)


def _bands_png(spec, st) -> bytes:
    b, n = st["bands"], st["samples"]
    k = np.asarray(b["iteration"], dtype=float)
    err = b["estimate_error"]
    what = "cost J and estimate error" if err else "cost J"
    fig, ax = new_figure(2 if err else 1, 1, 7.5, f"{spec['name']}: {what} per iteration over {n} samples "
                      f"({spec['model']}, scenario {spec['scenario']})")
    _band_panel(ax[0][0], k, b["J"], "J", True, n)
    if err:
        _band_panel(ax[1][0], k, err, "|delta_hat - Delta|", _positive_decades(err["p50"]), n)
        if spec.get("threshold") is not None:
            ax[1][0].axhline(spec["threshold"], color="k", ls="--", lw=1.0, label=f"threshold {fmt(spec['threshold'])}")
    for row in ax:
        row[0].legend(loc="best")
    iteration_axis(ax[-1][0])
    return _png(fig)


def _hist_panel(ax, values, passed, xlabel: str, line: Optional[float] = None) -> None:
    v = np.array(nan_for_none(values), dtype=float)
    ok, keep = np.asarray(passed, dtype=bool), np.isfinite(v)
    if not keep.any():
        ax.text(0.5, 0.5, "no finite value", transform=ax.transAxes, ha="center", va="center")
    else:
        bins = int(np.clip(round(math.sqrt(keep.sum())), 5, 30))
        if _positive_decades(v[keep]):
            from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

            edges = np.geomspace(v[keep].min(), v[keep].max(), bins + 1)
            ax.set_xscale("log")
            # labels at 1, 2 and 5 of each decade, plainly written: matplotlib's minor labels of a narrow range overlap
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
        else:
            edges = np.histogram_bin_edges(v[keep], bins=bins)
        groups = [(v[keep & ok], _PASS, f"passed ({int((keep & ok).sum())})"),
                  (v[keep & ~ok], _FAIL, f"failed ({int((keep & ~ok).sum())})")]
        groups = [g for g in groups if g[0].size]
        ax.hist([g[0] for g in groups], bins=edges, stacked=True, color=[g[1] for g in groups],
                label=[g[2] for g in groups])
    if line is not None:
        ax.axvline(line, color="k", ls="--", lw=1.0, label=f"threshold {fmt(line)}")
    if (~keep).any():
        ax.plot([], [], " ", label=f"no finite value: {int((~keep).sum())}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    ax.legend(loc="best")


def _conv_panel(ax, conv, iterations: int) -> None:
    from matplotlib.patches import Patch

    c = np.array([x for x in conv if x is not None], dtype=float)
    step = max(1, math.ceil(iterations / 40))
    if c.size:
        ax.hist(c, bins=np.arange(-0.5, iterations + step, step), color=_PASS)
    else:
        ax.text(0.5, 0.5, "no sample converged", transform=ax.transAxes, ha="center", va="center")
    ax.set_xlim(-0.5, iterations - 0.5)
    iteration_axis(ax)
    ax.set_xlabel("convergence iteration (error stays <= threshold)")
    ax.set_ylabel("samples")
    ax.legend(handles=[Patch(color=_PASS, label=f"converged: {c.size}"),
                       Patch(color="none", label=f"never converged: {len(conv) - c.size}")], loc="best")


def _histograms_png(spec, st) -> bytes:
    per = st["per_sample"]
    ok = [p["passed"] for p in per]
    panels = [lambda a: _hist_panel(a, [p["final_J"] for p in per], ok, "final J")]
    if spec.get("n_params"):
        panels.append(lambda a: _hist_panel(a, [p["final_error"] for p in per], ok, "final |delta_hat - Delta|",
                                            spec.get("threshold")))
        if spec.get("threshold") is not None:
            panels.append(lambda a: _conv_panel(a, [p["converged_at"] for p in per], int(spec["iterations"])))
    fig, ax = new_figure(1, len(panels), 1.2 + 4.2 * len(panels), f"{spec['name']}: final values of {len(per)} samples",
                      sharex=False)
    for a, draw in zip(ax[0], panels):
        draw(a)
    return _png(fig)


def _sensitivity_png(spec, st, records) -> Optional[bytes]:
    quantities = {q["name"]: q for q in spec.get("quantities", [])}
    per, ok = st["per_sample"], np.array([p["passed"] for p in st["per_sample"]])
    panels = []
    for key, label in (("final_J", "final J"), ("final_error", "final |delta_hat - Delta|")):
        best = max((s for s in st["sensitivity"] if s[key] is not None), key=lambda s: abs(s[key]), default=None)
        if best is not None:
            panels.append((key, label, best))
    if not panels:
        return None
    fig, ax = new_figure(1, len(panels), 1.2 + 4.4 * len(panels), f"{spec['name']}: final values against the most "
                      "influential quantity", sharex=False)
    for a, (key, label, s) in zip(ax[0], panels):
        q = quantities[s["quantity"]]
        x = np.array([float(r["params"][q["name"]]) for r in records])
        y = np.array(nan_for_none(p[key] for p in per), dtype=float)
        for mask, col, what in ((ok, _PASS, "passed"), (~ok, _FAIL, "failed")):
            if mask.any():
                a.plot(x[mask], y[mask], "o", ms=3.5, alpha=0.7, color=col, label=f"{what} ({int(mask.sum())})")
        if q.get("nominal") is not None:
            a.axvline(q["nominal"], color="0.4", ls=":", lw=1.0, label=f"nominal {fmt(q['nominal'])}")
        if _positive_decades(y):
            a.set_yscale("log")
        a.set_xlabel(f"{unit_label(q['name'], q.get('unit'))}   (Spearman rho = {fmt(s[key], 3)})")
        a.set_ylabel(label)
        a.legend(loc="best")
    return _png(fig)


# ---------------------------------------------------------------------------------------------------- report.md

def _pc(v: float) -> str:
    return f"{fmt(100 * v)} %"


def _row(name: str, s: Optional[dict]) -> List[str]:
    """A row of a summary: name, percentiles, samples."""
    return [name] + (["n/a"] * len(PERCENTILES) if s is None else [fmt_zero(s[f"p{p}"]) for p in PERCENTILES]) + \
        [str(s["samples"] if s else 0)]


def _header(spec, st, records) -> List[str]:
    n, qs = st["samples"], spec.get("quantities", [])
    of = "" if spec.get("samples", n) == n else f" (of the {spec['samples']} samples of the spec)"
    run = "".join(f", {what} {spec[k]}" for k, what in (("chunk_size", "chunks of"), ("engine", "engine:"))
                  if spec.get(k) is not None)
    L = [f"# Robustness campaign `{spec['name']}`: {spec['model']}", ""] + \
        ([spec["description"], ""] if spec.get("description") else []) + \
        [f"Scenario `{spec['scenario']}` run on {n} random samples{of} (seed {spec['seed']}{run}), "
         f"{spec['iterations']} learning iterations each, {spec.get('n_params', 0)} estimated parameter(s)"
         + (f"; {spec['how']}" if spec.get("how") else "") + f". The campaign is run again by `{spec['command']}`.",
         "", f"Numbers: {_DIGITS_TEXT}.", ""]
    diff = spec.get("plant_nominal_difference")
    if diff is not None:
        L += ["The true plant at its nominal parameters against the design model: largest relative difference of f "
              "and g at 32 states of the domain "
              + (f"below {ROUNDOFF_FLOOR:g} (the same model)." if diff == 0 else
                 f"{fmt(diff)} (not the design model: every sample is biased by it)."),
              ""]
    if not qs:
        return L + ["No quantity is varied: the samples differ only in what the scenario draws itself.", ""]
    rows = []
    for q in qs:
        x = [float(r["params"][q["name"]]) for r in records] or [math.nan]
        rows.append([q["name"], q["distribution"], fmt(q.get("nominal")), q.get("unit") or "", fmt(min(x)),
                     fmt(max(x))])
    return L + [f"Varied quantities ({len(qs)}):", ""] + \
        md_table(["quantity", "distribution", "nominal", "unit", "sampled min", "sampled max"], rows) + [""]


def _pass_lines(spec, st) -> List[str]:
    n, p, (lo, hi) = st["samples"], st["passed"], st["pass_rate_interval"]
    rate = "n/a" if st["pass_rate"] is None else _pc(st["pass_rate"])
    crit = ": " + "; ".join(c["name"] for c in st["criteria"]) if st["criteria"] else ""
    L = ["## Pass rate", "", f"**{p} of {n} samples pass** ({rate}; 95 % Wilson score interval {_pc(lo)} to "
         f"{_pc(hi)}). A sample passes when every criterion holds{crit}.", ""]
    rows = [["passed", str(p)]] + [[f"failed: {k}", str(st["failures"][k])] for k in FAILURE_KINDS]
    L += md_table(["outcome", "samples"], rows) + [""]
    if st["criteria"]:
        L += md_table(["criterion", "samples failing it", "samples where it was not evaluated"],
                       [[c["name"], str(c["failed"]), str(c["not_evaluated"])] for c in st["criteria"]]) + [""]
    return L


def _band_lines(spec, st) -> List[str]:
    b, n = st["bands"], st["samples"]
    L = ["## Cost and estimate error over the iterations", ""]
    if not b["iteration"]:
        return L + ["No sample completed an iteration.", ""]
    last = b["iteration"][-1]
    series = [("J", b["J"])] + ([("|d^-d|", b["estimate_error"])] if b["estimate_error"] else [])
    head = ["iteration", "samples"] + [f"{name} {'median' if p == 50 else f'{p} %'}" for name, _ in series
                                       for p in PERCENTILES]
    rows = [[str(k), str(b["J"]["samples"][k])] + [fmt_zero(s[f"p{p}"][k]) for _, s in series for p in PERCENTILES]
            for k in sorted({k for k in TABLE_ITERATIONS if k <= last} | {last})]
    err = " and of the estimate error |d^-d| = |delta_hat - Delta|" if len(series) > 1 else ""
    L += [f"Percentiles {', '.join(str(p) for p in PERCENTILES)} of J{err} per iteration k, over the samples that "
          "completed iteration k.", ""]
    fewer = [k for k, s in enumerate(b["J"]["samples"]) if s < n]
    if fewer:
        L += [f"From iteration {fewer[0]} on fewer than {n} samples completed the iteration ({b['J']['samples'][-1]} "
              f"completed the last, {last}): the statistics there are over those only.", ""]
    bad = sum(sum(s["nonfinite"]) for _, s in series)
    if bad:
        L += [f"{bad} non-finite value(s) left out.", ""]
    return L + ["![bands.png](bands.png)", ""] + md_table(head, rows) + [""]


def _final_lines(spec, st) -> List[str]:
    fin, n, c, iss = st["final"], st["samples"], st["final"]["convergence"], st["final"]["iss_worst_margin"]
    rows = [_row("final J", fin["J"]), _row("final J / J_0", fin["J_ratio"])] + \
        ([_row("final |d^-d|", fin["estimate_error"])] if spec.get("n_params") else []) + \
        ([_row("worst ISS margin", iss)] if iss else [])
    L = ["## Final values", "", "Over the samples with a finite value (a run without a final J has none):", ""]
    L += md_table(["quantity"] + [f"{p} %" if p != 50 else "median" for p in PERCENTILES] + ["samples"], rows)
    L += [""]
    if c is not None:
        it = c["iteration"]
        when = f", at iteration {fmt(it['p50'])} (median; 5 to 95 %: {fmt(it['p5'])} to {fmt(it['p95'])})" if it else ""
        L += [f"Convergence (|d^-d| stays <= {fmt(c['threshold'])} from some iteration on): {c['converged']} of {n} "
              f"samples{when}; {c['never']} never converged (not in the histogram, counted in its legend).", ""]
    elif spec.get("n_params"):
        L += ["No threshold is given, so no convergence iteration is counted.", ""]
    if iss:
        L += [f"ISS certificate: worst margin {fmt_zero(iss['min'])} over all samples; "
              f"{iss['violated']} sample(s) below -{ROUNDOFF_FLOOR:g}.", ""]
    return L + ["![histograms.png](histograms.png)", ""]


def _worst_lines(spec, st) -> List[str]:
    names = [q["name"] for q in spec.get("quantities", [])]
    L = ["## Worst samples", "",
         f"The {len(st['worst'])} worst: failed samples before passed ones; among the failed, faults and divergences "
         "before criterion failures; then by the largest final J / J_0 (a run without a final J first); then by "
         "index. Each is re-run alone by the command after it.", ""]
    rows = [[str(w["index"]), "pass" if w["passed"] else f"FAIL ({w['failure']})", f"{w['iterations']}",
             ", ".join(f"{k} = {fmt(w['params'][k])}" for k in names) or "-", fmt_zero(w["J_0"]),
             fmt_zero(w["final_J"]),
             "inf" if w["J_ratio"] is None else fmt(w["J_ratio"]), fmt(w["final_error"])] for w in st["worst"]]
    L += md_table(["sample", "result", "iterations", "parameters", "J_0", "final J", "final J / J_0",
                    "final |d^-d|"], rows) + [""]
    for w in st["worst"]:
        why = ([f"fault: {w['fault']}"] if w["fault"] else []) + \
            [f"failed {c['name']}: {c['measured']} (expected {c['expected']})" for c in w["failed_checks"]]
        L.append(f"- sample {w['index']}: " + "".join(f"{y}; " for y in why) + f"`{w['command']}`")
    return L + [""]


def _sensitivity_lines(spec, st, figure: bool) -> List[str]:
    if not st["sensitivity"]:
        return []
    cols = [("final_J", "final J")] + ([("final_error", "final |d^-d|")] if spec.get("n_params") else []) + \
        [("passed", "pass (0/1)")]
    rows = [[s["quantity"]] + [fmt(s[k], 3) for k, _ in cols] for s in st["sensitivity"]]
    L = ["## Sensitivity", "", "Spearman rank correlation (average ranks for ties) of each varied quantity with the "
         "final values, over the samples where both are finite, sorted by the largest absolute value; n/a: the "
         "quantity or the value is constant, or fewer than 3 samples have both.", ""]
    L += md_table(["quantity"] + [c for _, c in cols], rows) + [""]
    return L + (["![sensitivity.png](sensitivity.png)", ""] if figure else [])


def campaign_files(spec: dict, records: Sequence[dict]) -> Dict[str, Union[str, bytes]]:
    """The files of the campaign report (not written): ``report.md``, ``report.json`` and the PNG figures.

    ``report.json`` is :func:`~esiac_sym.artifacts.dumps_json` of ``round_sig`` of ``{"model", "files",
    "spec", "statistics"}`` (:func:`campaign_statistics`); ``"files"`` lists every file, so the folder can
    be written by :func:`~esiac_sym.artifacts.write_folder` with ``marker="report.json"``. The same bytes
    run to run. ``bands.png`` is left out when no sample completed an iteration, ``sensitivity.png`` when
    no quantity has a defined rank correlation with a final value.

    Raises
    ------
    ValueError
        As :func:`campaign_statistics`.
    """
    import matplotlib

    st = campaign_statistics(spec, records)
    with matplotlib.rc_context(RC):
        figs = {"histograms.png": _histograms_png(spec, st)}
        if st["bands"]["iteration"]:
            figs["bands.png"] = _bands_png(spec, st)
        sens = _sensitivity_png(spec, st, records)
    if sens is not None:
        figs["sensitivity.png"] = sens
    md = _header(spec, st, records) + _pass_lines(spec, st) + _band_lines(spec, st) + _final_lines(spec, st) + \
        _worst_lines(spec, st) + _sensitivity_lines(spec, st, sens is not None)
    files: Dict[str, Union[str, bytes]] = {"report.md": "\n".join(md).rstrip("\n") + "\n", **figs}
    record = {"model": spec["model"], "files": sorted(set(files) | {"report.json"}), "spec": spec, "statistics": st,
              "provenance": provenance()}
    files["report.json"] = dumps_json(round_sig(record))
    return files


def sample_files(spec: dict, run, system) -> Dict[str, Union[str, bytes]]:
    """The files of one re-run sample (``--campaign NAME --sample K``): ``report.md``, ``sample.json``, ``sample.png``.

    ``run`` is a :class:`~esiac_sym.verify.campaigns.sample.SampleRun` (its record and its first and last cycle);
    ``sample.json`` holds the record at full precision (it is this machine's run, not rounded).
    """
    import matplotlib

    rec = run.record
    idx = rec["index"]
    J = np.asarray(rec["J"], dtype=float)
    err = np.asarray(rec["estimate_error"], dtype=float)
    files: Dict[str, Union[str, bytes]] = {}
    with matplotlib.rc_context(RC):
        rows = 1 + (run.X_first is not None)
        fig, axes = new_figure(rows, 2, 10.0, f"campaign {spec['name']}, sample {idx}", sharex=False)
        axes = np.atleast_2d(axes)
        k = np.arange(J.size)
        axes[0, 0].plot(k, J, ".-")
        axes[0, 0].set_ylabel("J")
        iteration_axis(axes[0, 0])
        if err.size:
            axes[0, 1].plot(k, err, ".-", color=_FAIL)
            if spec.get("threshold"):
                axes[0, 1].axhline(spec["threshold"], color="0.4", ls=":", label="threshold")
                axes[0, 1].legend(loc="best")
            axes[0, 1].set_ylabel("|delta_hat - Delta|")
            iteration_axis(axes[0, 1])
        else:
            axes[0, 1].set_axis_off()
        if run.X_first is not None:
            units = system.state_units or [""] * system.n
            for col, (X, what) in enumerate(((run.X_first, "first"), (run.X_last, f"last ({J.size - 1})"))):
                ax = axes[1, col]
                for i, nm in enumerate(system.state_names):
                    ax.plot(run.tau, X[i], label=unit_label(nm, units[i]))
                ax.set_xlabel(f"tau ({system.time_unit})")
                ax.set_title(f"states, {what} iteration")
                ax.legend(loc="best", fontsize="small")
        files["sample.png"] = _png(fig)
    checks = [[c["name"], {True: "pass", False: "FAIL", None: "n/a"}[c["passed"]], c["measured"], c["expected"]]
              for c in rec["checks"]]
    md = [f"# Campaign {spec['name']}: sample {idx}", "",
          f"Model `{spec['model']}`, scenario `{spec['scenario']}`, seed {spec['seed']}: sample {idx} re-run alone "
          f"by `{spec['command']} --sample {idx}`.", "", "## Parameters", ""]
    md += md_table(["quantity", "value"], [[q, fmt(v)] for q, v in rec["params"].items()]) + [""]
    outcome = "passed" if rec["passed"] else f"FAILED ({rec['failure']})"
    md += ["## Outcome", "",
           f"{outcome}; {rec['iterations']} iterations" + (f"; {rec['fault']}" if rec["fault"] else "") + ".", ""]
    if checks:
        md += md_table(["criterion", "result", "measured", "expected"], checks) + [""]
    if J.size:
        md += [f"J: {fmt(J[0])} at iteration 0, {fmt(J[-1])} at the last" + (
            f"; estimate error {fmt(err[0])} to {fmt(err[-1])}" if err.size else "") + ".", ""]
    md += ["![sample.png](sample.png)", ""]
    files["report.md"] = "\n".join(md)
    files["sample.json"] = dumps_json({"campaign": spec["name"], "sample": idx, "spec": spec, "record": rec})
    return files
