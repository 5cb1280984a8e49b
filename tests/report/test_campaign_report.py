"""The report of a robustness campaign (esiac_sym.report.campaign) on synthetic records of known distributions.

Every statistic is checked against a computation of its own: percentiles by ``np.percentile`` on the
stored lists, the Wilson interval by a hand-worked value and by the roots of its quadratic, the rank
correlation by ``scipy.stats.spearmanr``, the worst samples by a sort written out here.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from esiac_sym.artifacts import write_folder
from esiac_sym.numbers import DIAGNOSTIC_DIGITS
from esiac_sym.report.campaign import campaign_files
from esiac_sym.verify.campaigns.statistics import (FAILURE_KINDS, PERCENTILES, WORST_SAMPLES, campaign_statistics,
                                                  spearman, wilson_interval)

N, ITER = 200, 40
COMMAND = "esiac-design examples/manipulator_time_varying.py --campaign robustness"


def make_spec(n_params: int = 2, threshold=0.27, samples: int = N) -> dict:
    return {"name": "robustness", "model": "examples/manipulator_time_varying.py", "scenario": "paper",
            "samples": samples, "seed": 2026, "chunk_size": 8, "iterations": ITER, "n_params": n_params,
            "quantities": [{"name": "plant.m1", "distribution": "Uniform(8, 12)", "nominal": 10.0, "unit": "kg"},
                           {"name": "plant.l1", "distribution": "Normal(1, 0.05)", "nominal": 1.0, "unit": "m"},
                           {"name": "x0.q1", "distribution": "Uniform(-0.1, 0.1)", "nominal": None, "unit": "rad"},
                           {"name": "plant.g", "distribution": "Fixed(9.81)", "nominal": 9.81, "unit": "m/s^2"}],
            "threshold": threshold, "criteria": ["ISS certificate along the trajectory", "cost bounded"],
            "command": COMMAND, "engine": "local processes (2 workers)"}


def make_records(n: int = N, n_params: int = 2, threshold=0.27, seed: int = 7) -> list:
    """Samples whose final J grows with m1 (rank correlation near 1), with faults, divergences and criterion failures.

    J_k = J_0 (a + (1 - a) exp(-k / 8)), a increasing in m1; the estimate error decays like exp(-k / tau).
    Every 17th sample faults (fewer iterations), every 23rd diverges (J grows), every 11th fails a criterion.
    """
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(n):
        m1, l1, q1 = rng.uniform(8, 12), rng.normal(1, 0.05), rng.uniform(-0.1, 0.1)
        j0 = float(rng.lognormal(0.0, 0.3))
        a = 0.05 + 0.04 * (m1 - 8) + 0.01 * rng.random()
        kind = "fault" if i % 17 == 5 else "divergence" if i % 23 == 3 else "criterion" if i % 11 == 2 else None
        its = int(rng.integers(1, ITER)) if kind == "fault" else ITER
        k = np.arange(its)
        J = j0 * (a + (1 - a) * np.exp(-k / 8.0))
        if kind == "divergence":
            J = j0 * np.exp(k / 10.0)
        err = (0.8 * np.exp(-k / rng.uniform(3, 15)) + 0.01 * rng.random()) if n_params else np.zeros(0)
        conv = None
        if n_params and threshold is not None:
            below = err <= threshold
            conv = next((j for j in range(its) if below[j:].all()), None)
        checks = [{"name": "ISS certificate along the trajectory", "passed": kind != "criterion",
                   "measured": "min margin 0.1", "expected": ">= 0"},
                  {"name": "cost bounded", "passed": None if kind == "fault" else kind != "divergence",
                   "measured": f"max J {J.max():.4g}", "expected": "< 100"}]
        recs.append({"index": i, "params": {"plant.m1": m1, "plant.l1": l1, "x0.q1": q1, "plant.g": 9.81},
                     "iterations": its, "J": J.tolist(), "estimate_error": err.tolist(),
                     "iss_worst": (0.1 - 0.001 * k).tolist(), "iss_worst_margin": float(0.1 - 0.001 * (its - 1)),
                     "converged_at": conv, "final_error": float(err[-1]) if n_params else None,
                     "final_J": float(J[-1]), "passed": kind is None, "failure": kind,
                     "fault": f"integrator failed at t = {its}.5 s" if kind == "fault" else None, "checks": checks})
    return recs


@pytest.fixture(scope="module")
def campaign():
    spec, recs = make_spec(), make_records()
    return spec, recs, campaign_statistics(spec, recs), campaign_files(spec, recs)


# ------------------------------------------------------------------------------------------ the two estimators


def test_wilson_interval_against_a_hand_worked_value():
    # 45 of 50 at 95 %: p = 0.9, z^2/n = 0.0768292, centre = 0.938415 / 1.0768292 = 0.871462,
    # half = 1.959964 sqrt(0.0018 + 0.000384146) / 1.0768292 = 0.085063
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.786399, abs=2e-6) and hi == pytest.approx(0.956525, abs=2e-6)


@pytest.mark.parametrize("passed, n", [(45, 50), (1, 7), (163, 200), (0, 12), (12, 12), (3, 1000)])
def test_wilson_interval_bounds_solve_its_quadratic(passed, n):
    """The bounds are the roots of (p_hat - p)^2 = z^2 p (1 - p) / n (a second method)."""
    z, ph = 1.959963984540054, passed / n
    roots = np.sort(np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph]).real)
    assert wilson_interval(passed, n) == pytest.approx(tuple(roots), abs=1e-12)
    assert wilson_interval(passed, n, z=2.5758293035489) != pytest.approx(tuple(roots), abs=1e-4)  # 99 % wider


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="passed must be in 0 .. n = 5, got 6"):
        wilson_interval(6, 5)


@pytest.mark.parametrize("seed", range(6))
def test_spearman_against_scipy_with_ties(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 80))
    x = np.round(rng.normal(size=n), 1)  # ties in x
    y = np.round(x + rng.normal(scale=0.7, size=n) * (seed % 3), 0)  # more ties in y; seed % 3 == 0: y a step of x
    assert spearman(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)


def test_spearman_drops_non_finite_pairs_and_says_nan_when_undefined():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=30), rng.normal(size=30)
    y[[2, 7]], x[11] = np.nan, np.inf
    keep = np.isfinite(x) & np.isfinite(y)
    assert spearman(x, y) == pytest.approx(stats.spearmanr(x[keep], y[keep]).statistic, abs=1e-12)
    assert math.isnan(spearman(np.full(10, 2.0), np.arange(10.0)))  # constant x
    assert math.isnan(spearman(np.arange(10.0), np.ones(10)))  # constant y
    assert math.isnan(spearman([1.0, 2.0, np.nan], [1.0, 2.0, 3.0]))  # 2 finite pairs
    assert spearman([1, 2, 3], [3, 2, 1]) == -1.0


# ------------------------------------------------------------------------------------------ the statistics


@pytest.mark.slow
def test_percentile_bands_against_numpy(campaign):
    spec, recs, st, files = campaign
    b = st["bands"]
    assert b["iteration"] == list(range(ITER))
    for key in ("J", "estimate_error"):
        for k in (0, 1, 7, 20, ITER - 1):
            col = [r[key][k] for r in recs if len(r[key]) > k]
            assert b[key]["samples"][k] == len(col)
            got = [b[key][f"p{p}"][k] for p in PERCENTILES]
            assert got == pytest.approx(np.percentile(col, [5, 50, 95]), rel=1e-12)
    faulted = [r for r in recs if r["iterations"] < ITER]
    assert faulted and b["J"]["samples"][-1] == N - len(faulted) < N


@pytest.mark.slow
def test_bands_leave_non_finite_values_out_and_count_them():
    spec, recs = make_spec(), make_records(n=30)
    recs[4]["J"][3] = math.inf
    recs[9]["J"][3] = math.nan
    b = campaign_statistics(spec, recs)["bands"]["J"]
    col = [r["J"][3] for r in recs if len(r["J"]) > 3 and math.isfinite(r["J"][3])]
    assert b["nonfinite"][3] == 2 and b["nonfinite"][2] == 0
    assert b["p50"][3] == pytest.approx(float(np.median(col)), rel=1e-12)
    assert "2 non-finite value(s) left out" in campaign_files(spec, recs)["report.md"]


def test_pass_rate_failures_and_criteria(campaign):
    spec, recs, st, files = campaign
    passed = sum(r["passed"] for r in recs)
    assert st["passed"] == passed and st["samples"] == N and 0 < passed < N
    assert st["pass_rate"] == passed / N
    assert st["pass_rate_interval"] == list(wilson_interval(passed, N))
    for kind in FAILURE_KINDS:
        assert st["failures"][kind] == sum(r["failure"] == kind for r in recs) > 0
    assert sum(st["failures"].values()) == N - passed
    crit = {c["name"]: c for c in st["criteria"]}
    assert list(crit) == spec["criteria"]
    assert crit["cost bounded"]["failed"] == st["failures"]["divergence"]
    assert crit["cost bounded"]["not_evaluated"] == st["failures"]["fault"]
    assert crit["ISS certificate along the trajectory"]["failed"] == st["failures"]["criterion"]
    md = files["report.md"]
    lo, hi = wilson_interval(passed, N)
    assert f"**{passed} of {N} samples pass** ({100 * passed / N:.4g} %; 95 % Wilson score interval " \
           f"{100 * lo:.4g} % to {100 * hi:.4g} %)" in md


def test_final_values_and_convergence(campaign):
    spec, recs, st, files = campaign
    fin = st["final"]
    fj = [r["final_J"] for r in recs]
    assert [fin["J"][f"p{p}"] for p in PERCENTILES] == pytest.approx(np.percentile(fj, [5, 50, 95]), rel=1e-12)
    ratio = [r["final_J"] / r["J"][0] for r in recs]
    assert fin["J_ratio"]["max"] == pytest.approx(max(ratio), rel=1e-12)
    conv = [r["converged_at"] for r in recs if r["converged_at"] is not None]
    c = fin["convergence"]
    assert c["converged"] == len(conv) and c["never"] == N - len(conv) and c["threshold"] == 0.27
    assert c["iteration"]["p50"] == pytest.approx(float(np.median(conv)))
    assert fin["iss_worst_margin"]["min"] == pytest.approx(min(r["iss_worst_margin"] for r in recs))


def _record(i, passed, failure, J, fault=None):
    return {"index": i, "params": {"plant.m1": 10.0 + i, "plant.l1": 1.0, "x0.q1": 0.0, "plant.g": 9.81},
            "iterations": len(J), "J": J, "estimate_error": [0.5] * len(J), "iss_worst": [0.1] * len(J),
            "iss_worst_margin": 0.1 if J else None, "converged_at": None, "final_error": 0.5 if J else None,
            "final_J": J[-1] if J else None, "passed": passed, "failure": failure, "fault": fault,
            "checks": [{"name": "cost bounded", "passed": passed, "measured": "m", "expected": "e"}]}


def test_worst_samples_order_by_hand():
    """Failed before passed; faults and divergences before criterion failures; then final J / J_0, largest first."""
    recs = [_record(0, True, None, [1.0, 90.0]),             # passed, ratio 90: last despite its ratio
            _record(1, False, "criterion", [1.0, 3.0]),      # ratio 3
            _record(2, False, "fault", [2.0, 1.0], "boom"),  # ratio 0.5
            _record(3, False, "divergence", [1.0, 50.0]),    # ratio 50
            _record(4, False, "criterion", [1.0, 7.0]),      # ratio 7
            _record(5, False, "fault", [], "at once"),       # no J at all: infinite ratio
            _record(6, True, None, [1.0, 0.1]),
            _record(7, False, "divergence", [1.0, 50.0])]    # tie with 3: by index
    spec = make_spec(samples=8)
    st = campaign_statistics(spec, recs)
    assert [w["index"] for w in st["worst"]] == [5, 3, 7, 2, 4][:WORST_SAMPLES]
    assert st["worst"][0]["J_ratio"] is None and st["worst"][1]["J_ratio"] == 50.0
    md = campaign_files(spec, recs)["report.md"]
    assert f"- sample 5: fault: at once; failed cost bounded: m (expected e); `{COMMAND} --sample 5`" in md
    assert f"- sample 3: failed cost bounded: m (expected e); `{COMMAND} --sample 3`" in md
    assert md.index("| 5 | FAIL (fault) |") < md.index("| 3 | FAIL (divergence) |") < md.index("| 4 | FAIL (criterion)")


def test_rerun_commands(campaign):
    spec, recs, st, files = campaign
    md = files["report.md"]
    assert len(st["worst"]) == WORST_SAMPLES
    for w in st["worst"]:
        assert w["command"] == f"{COMMAND} --sample {w['index']}"
        assert f"`{COMMAND} --sample {w['index']}`" in md
    assert f"The campaign is run again by `{COMMAND}`." in md
    assert "(seed 2026, chunks of 8, engine: local processes (2 workers))" in md


def test_sensitivity_against_scipy(campaign):
    spec, recs, st, files = campaign
    sens = {s["quantity"]: s for s in st["sensitivity"]}
    m1 = [r["params"]["plant.m1"] for r in recs]
    assert sens["plant.m1"]["final_J"] == pytest.approx(stats.spearmanr(m1, [r["final_J"] for r in recs]).statistic,
                                                        abs=1e-12)
    assert sens["plant.m1"]["passed"] == pytest.approx(stats.spearmanr(m1, [r["passed"] for r in recs]).statistic,
                                                       abs=1e-12)
    assert sens["plant.m1"]["final_J"] > 0.5  # final J grows with m1 by construction
    assert sens["plant.g"] == {"quantity": "plant.g", "final_J": None, "final_error": None, "passed": None}
    assert st["sensitivity"][0]["quantity"] == "plant.m1" and st["sensitivity"][-1]["quantity"] == "plant.g"
    top = [max(abs(v) for k, v in s.items() if k != "quantity" and v is not None) for s in st["sensitivity"][:-1]]
    assert top == sorted(top, reverse=True)
    assert "| plant.g | n/a | n/a | n/a |" in files["report.md"]


# ------------------------------------------------------------------------------------------ the files


@pytest.mark.slow
def test_files_are_the_same_bytes_twice_and_ignore_the_users_rc(campaign):
    import matplotlib

    spec, recs, _, a = campaign
    with matplotlib.rc_context({"font.size": 20, "lines.linewidth": 4, "axes.grid": False}):
        b = campaign_files(spec, recs)
    assert sorted(a) == ["bands.png", "histograms.png", "report.json", "report.md", "sensitivity.png"]
    assert a == b
    for name in ("bands.png", "histograms.png", "sensitivity.png"):
        assert a[name][:8] == b"\x89PNG\r\n\x1a\n" and len(a[name]) > 20000
        assert b"Software" not in a[name] and b"atplotlib" not in a[name]  # no version: the bytes depend on the data


def test_report_json_holds_the_rounded_statistics_and_marks_the_folder(campaign, tmp_path):
    spec, recs, st, files = campaign
    rec = json.loads(files["report.json"])
    assert rec["spec"] == json.loads(json.dumps(spec)) and rec["files"] == sorted(files)
    assert rec["statistics"]["passed"] == st["passed"]
    assert rec["statistics"]["bands"]["J"]["p50"] == pytest.approx(st["bands"]["J"]["p50"], rel=1e-5)

    def digits(v):
        if isinstance(v, float) and math.isfinite(v) and v != 0:  # the significant digits of its shortest repr
            yield len(repr(abs(v)).split("e")[0].replace(".", "").strip("0"))
        elif isinstance(v, dict):
            for x in v.values():
                yield from digits(x)
        elif isinstance(v, list):
            for x in v:
                yield from digits(x)

    assert max(digits(rec["statistics"])) <= DIAGNOSTIC_DIGITS < max(digits(st))
    out = write_folder(str(tmp_path / "campaign"), files, model=spec["model"], marker="report.json")
    assert sorted(p.name for p in (tmp_path / "campaign").iterdir()) == sorted(files) and out


def test_report_sections_and_bands_table(campaign):
    spec, recs, st, files = campaign
    md = files["report.md"]
    for head in ("# Robustness campaign `robustness`", "## Pass rate", "## Cost and estimate error over the iterations",
                 "## Final values", "## Worst samples", "## Sensitivity"):
        assert head in md
    for fig in ("bands.png", "histograms.png", "sensitivity.png"):
        assert f"![{fig}]({fig})" in md
    assert "| plant.m1 | Uniform(8, 12) | 10 | kg |" in md and "| x0.q1 | Uniform(-0.1, 0.1) | n/a | rad |" in md
    lines = md.splitlines()
    at = lines.index(next(ln for ln in lines if ln.startswith("| iteration | samples | J 5 % | J median |")))
    rows = lines[at + 2:lines.index("", at)]
    assert [int(r.split(" | ")[0][2:]) for r in rows] == [0, 1, 5, 10, 20, ITER - 1]
    last = rows[-1].split(" | ")
    assert int(last[1]) == st["bands"]["J"]["samples"][-1] and last[3] == f"{st['bands']['J']['p50'][-1]:.4g}"
    first_short = next(k for k, n in enumerate(st["bands"]["J"]["samples"]) if n < N)
    assert f"From iteration {first_short} on fewer than {N} samples completed the iteration" in md


def test_without_estimated_parameters():
    spec, recs = make_spec(n_params=0, threshold=None), make_records(n=60, n_params=0, threshold=None)
    st = campaign_statistics(spec, recs)
    assert st["bands"]["estimate_error"] is None and st["final"]["estimate_error"] is None
    assert st["final"]["convergence"] is None
    assert all(s["final_error"] is None for s in st["sensitivity"])
    files = campaign_files(spec, recs)
    md = files["report.md"]
    assert "|d^-d|" not in md and "Convergence" not in md and "estimate error |d^-d|" not in md
    assert "| quantity | final J | pass (0/1) |" in md
    assert {"bands.png", "histograms.png", "report.json", "report.md"} <= set(files)
    assert files == campaign_files(spec, recs)


@pytest.mark.slow
def test_without_a_threshold():
    spec, recs = make_spec(threshold=None), make_records(n=40, threshold=None)
    st = campaign_statistics(spec, recs)
    assert st["final"]["convergence"] is None and st["final"]["estimate_error"]["samples"] == 40
    assert "No threshold is given, so no convergence iteration is counted." in campaign_files(spec, recs)["report.md"]


def test_every_sample_faults_before_its_first_iteration():
    recs = [_record(i, False, "fault", [], "integrator failed") for i in range(3)]
    spec = make_spec(samples=3)
    st = campaign_statistics(spec, recs)
    assert st["bands"]["iteration"] == [] and st["passed"] == 0 and st["final"]["J"] is None
    files = campaign_files(spec, recs)
    assert "bands.png" not in files and "sensitivity.png" not in files
    assert "No sample completed an iteration." in files["report.md"]
    assert json.loads(files["report.json"])["files"] == sorted(files)


def test_criteria_named_by_the_checks_and_the_optional_spec_keys():
    """A spec naming its criteria otherwise than the checks do: the rows are what the checks evaluated."""
    spec, recs = make_spec(samples=30), make_records(n=30)
    spec["criteria"] = ["ISSMargin", "CostBounded"]
    for k in ("engine", "chunk_size"):
        del spec[k]
    spec.update(description="Masses and lengths within their tolerances.", how="each sample simulated by CVODES")
    st = campaign_statistics(spec, recs)
    assert [c["name"] for c in st["criteria"]] == ["ISS certificate along the trajectory", "cost bounded"]
    md = campaign_files(spec, recs)["report.md"]
    assert "n/a" not in md.split("Numbers:")[0] and "engine" not in md.split("Numbers:")[0]
    assert "Masses and lengths within their tolerances.\n" in md
    assert "(seed 2026), 40 learning iterations each, 2 estimated parameter(s); each sample simulated by CVODES." in md
    assert "every criterion holds: ISS certificate along the trajectory; cost bounded." in md


def test_records_must_be_indexed_in_order():
    spec, recs = make_spec(), make_records(n=10)
    with pytest.raises(ValueError, match=r"sorted by index 0 \.\. 8, each once; got indices \[0, 1, 2, 3, 5"):
        campaign_statistics(spec, recs[:4] + recs[5:])
    del recs[3]["params"]["plant.l1"]
    with pytest.raises(ValueError, match="sample 3 lacks a varied quantity"):
        campaign_statistics(spec, recs)


if __name__ == "__main__":  # the report of the synthetic campaign, to look at: python tests/report/test_campaign_report.py DIR
    import sys

    write_folder(sys.argv[1], campaign_files(make_spec(), make_records()), model=make_spec()["model"],
                 marker="report.json")
