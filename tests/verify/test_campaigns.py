"""Robustness campaigns: distributions, the per-sample run against independent integrations, engines, resume, kills."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

import esiac_sym as es
from esiac_sym.workflow.campaigns import _Factory, _fingerprint, run_campaigns
from esiac_sym.errors import DesignError
from esiac_sym.verify.campaigns import engines
from esiac_sym.verify.campaigns.spec import sample_values
from esiac_sym.verify.campaigns.sample import CampaignRunner
from esiac_sym.verify.campaigns.distributions import Fixed
from esiac_sym.verify.verification import compute_metrics
from esiac_sym.verify.simulate import Simulator

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TV = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
SD = os.path.join(ROOT, "examples", "manipulator_state_dependent.py")


@pytest.fixture(scope="module")
def tv():
    mf = es.load_model_file(TV)
    return mf, es.design(mf.system, mf.design)


def _camp(mf, **kw):
    base = mf.design.campaigns[0]
    args = dict(scenario="paper", samples=8, seed=5, plant=base.plant, delta=base.delta, vary=base.vary)
    args.update(kw)
    return es.Campaign(**args)


# -- distributions ------------------------------------------------------------------------------------------------
def test_distributions_are_seeded_per_sample_and_follow_their_laws():
    c = es.Campaign(scenario="s", seed=3, vary={"x0": es.Uniform([0, 1], [1, 3]), "delta": es.Normal(2.0, 0.5),
                                                "noise.J": es.TruncatedNormal(0.0, 1.0, -0.5, 2.0)})
    sizes = {"x0": 2, "delta": 3, "noise.J": 1}
    a, b = sample_values(c, 17, sizes), sample_values(c, 17, sizes)
    assert all(np.array_equal(a[k], b[k]) for k in a)  # reproducible
    assert not np.array_equal(a["delta"], sample_values(c, 18, sizes)["delta"])
    draws = {k: np.array([sample_values(c, i, sizes)[k] for i in range(4000)]) for k in sizes}
    x0 = draws["x0"]
    assert np.all(x0[:, 0] >= 0) and np.all(x0[:, 0] <= 1) and np.all(x0[:, 1] >= 1) and np.all(x0[:, 1] <= 3)
    assert stats.kstest(x0[:, 1], stats.uniform(1, 2).cdf).pvalue > 1e-3
    assert stats.kstest(draws["delta"][:, 2], stats.norm(2.0, 0.5).cdf).pvalue > 1e-3
    tn = draws["noise.J"][:, 0]
    assert tn.min() >= -0.5 and tn.max() <= 2.0
    assert stats.kstest(tn, stats.truncnorm(-0.5, 2.0).cdf).pvalue > 1e-3


def test_grid_enumerates_the_product_and_choice_picks_values():
    c = es.Campaign(scenario="s", vary={"plant.a": es.Grid([1.0, 2.0, 3.0]), "plant.b": es.Grid([10.0, 20.0]),
                                        "delta": es.Choice([[1.0, 2.0], [3.0, 4.0]])}, plant=lambda a=1, b=1: None)
    assert c.grid == 6 and c.sample_count() == 6
    sizes = {"plant.a": 1, "plant.b": 1, "delta": 2}
    pts = [(float(v["plant.a"][0]), float(v["plant.b"][0])) for v in (sample_values(c, i, sizes) for i in range(6))]
    assert pts == [(1, 10), (1, 20), (2, 10), (2, 20), (3, 10), (3, 20)]
    picks = {tuple(sample_values(c, i, sizes)["delta"]) for i in range(40)}
    assert picks == {(1.0, 2.0), (3.0, 4.0)}


@pytest.mark.parametrize("kw, match", [
    ({"vary": {"mass": 1.0}}, "cannot vary 'mass'"),
    ({"vary": {"plant.m1": es.Uniform(1, 2)}}, "plant.<arg> keys need Campaign"),
    ({"vary": {"x0": 0.0, "dx0": 0.0}}, "x0 or dx0, not both"),
    ({"samples": 0}, "samples must be an integer >= 1"),
    ({"name": "a b"}, "Campaign name"),
    ({"vary": {"delta": "big"}}, "must be a distribution"),
])
def test_bad_campaigns_are_refused_with_a_reason(kw, match):
    with pytest.raises(DesignError, match=match):
        es.Campaign(scenario="paper", **kw)


def test_bad_distributions_are_refused():
    for make, match in [(lambda: es.Uniform(2, 1), "lo <= hi"), (lambda: es.Normal(0, -1), "std must be >= 0"),
                        (lambda: es.TruncatedNormal(0, 1, 50, 60), "holds only"),
                        (lambda: es.Choice([]), "non-empty"), (lambda: es.Uniform([0, 1], [1, 2, 3]), "lengths")]:
        with pytest.raises(DesignError, match=match):
            make()


def test_campaign_that_does_not_fit_the_design(tv):
    mf, res = tv
    for kw, match in [({"scenario": "nope"}, "no scenario 'nope'"),
                      ({"vary": {"plant.m9": es.Uniform(1, 2)}}, "no argument 'm9'"),
                      ({"vary": {"x0": es.Uniform([0, 0], [1, 1])}}, "has 2 entries but x0 has 4"),
                      ({"vary": {"noise.x": 0.1}, "scenario": "at_rest"}, "need a scenario integrated with fixed-step")]:
        with pytest.raises(DesignError, match=match):
            CampaignRunner(res, _camp(mf, **kw))


# -- one sample against independent computations -----------------------------------------------------------------
def test_nominal_sample_equals_the_scenario_simulator(tv):
    mf, res = tv
    runner = CampaignRunner(res, es.Campaign(scenario="paper", vary={}, plant=mf.design.campaigns[0].plant))
    assert "fused RK4" in runner.how and runner.plant_difference < 1e-13
    rec = runner.run(0).record
    sim = Simulator(res, mf.design.scenarios[0]).run(progress=False)
    m = compute_metrics(res, sim)
    np.testing.assert_allclose(rec["J"], sim.J, rtol=1e-12)
    np.testing.assert_allclose(rec["estimate_error"], m.estimate_error, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rec["iss_worst"], m.iss_worst_per_iteration, rtol=1e-9, atol=1e-12)
    assert rec["passed"] and [c["passed"] for c in rec["checks"]] == [True, True, True]


def test_mismatched_plant_against_scipy(tv):
    """Iteration 0 of a sample with other masses, lengths, Delta(t) and x0, against solve_ivp of the same loop."""
    mf, res = tv
    runner = CampaignRunner(res, _camp(mf))
    vals = runner.values(3)
    p = runner.params(vals)
    rec = runner.run(3).record
    links = es.library.ManipulatorParams(m1=p["plant.m1"], m2=p["plant.m2"], l1=p["plant.l1"], l2=p["plant.l2"],
                                         lc1=p["plant.l1"] / 2, lc2=p["plant.l2"] / 2,
                                         I1=p["plant.m1"] * p["plant.l1"] ** 2 / 12,
                                         I2=p["plant.m2"] * p["plant.l2"] ** 2 / 12)
    true = es.library.two_link_manipulator(params=links)
    x, tau = true.system.x, ca.SX.sym("tau")
    yd = res.reference.generator(tau)
    u = res.controller.controller(x, yd, np.zeros(2))  # the design's controller, delta_hat = 0 at iteration 0
    delta = ca.vertcat(p["delta.a1"] - p["delta.b1"] * ca.sin(0.01 * tau),
                       p["delta.a2"] - p["delta.b2"] * ca.cos(0.01 * tau))
    qdd = ca.solve(true.H, u - ca.mtimes(true.C, x[2:]) - true.G) + delta
    rhs = ca.Function("rhs", [tau, x], [ca.vertcat(x[2:], qdd, res.cost_integrand(x, yd))])
    x0 = np.array(runner.x0) + vals["dx0"]
    sol = solve_ivp(lambda t, z: np.array(rhs(t, z[:4])).ravel(), (0, 4.0), np.append(x0, 0.0), rtol=1e-11,
                    atol=1e-12, method="DOP853")
    assert rec["J"][0] == pytest.approx(sol.y[4, -1], rel=1e-6)
    mean = [p["delta.a1"] - p["delta.b1"] * (1 - np.cos(0.04)) / 0.04,
            p["delta.a2"] - p["delta.b2"] * np.sin(0.04) / 0.04]  # the cycle means of Delta(t) over [0, 4]
    assert rec["estimate_error"][0] == pytest.approx(np.linalg.norm(mean), rel=1e-6)


def test_faulting_sample_is_recorded_and_others_go_on(tv):
    mf, res = tv
    runner = CampaignRunner(res, _camp(mf, vary={"dx0": es.Choice([[0.0] * 4, [1e4] * 4])}, samples=20))
    recs = [runner.run(i).record for i in range(12)]
    kinds = {r["failure"] for r in recs}
    bad = [r for r in recs if r["failure"] in ("fault", "divergence")]
    good = [r for r in recs if r["params"]["dx0.q1"] == 0.0]
    assert bad and good and all(r["passed"] for r in good), kinds
    assert all(r["fault"] and r["iterations"] < 100 and not r["passed"] for r in bad)


@pytest.mark.slow
def test_measurement_noise_is_seeded_continuous_and_enters_where_documented(tv):
    mf, res = tv
    base = CampaignRunner(res, es.Campaign(scenario="paper", vary={}, seed=4)).run(2).record

    def run(vary):
        r = CampaignRunner(res, es.Campaign(scenario="paper", vary=vary, seed=4))
        return r.run(2).record, r.run(2).record

    (a, a2), (z, _) = run({"noise.J": 0.05}), run({"noise.J": 0.0})
    assert a == a2 and z["J"] == base["J"]  # reproducible; zero noise is no noise
    assert a["J"][0] == base["J"][0] and a["J"][5:] != base["J"][5:]  # the MES sees the noisy J, the plant not
    (tiny, _), (big, _) = run({"noise.x": 1e-9}), run({"noise.y": 0.01})
    assert tiny["J"][0] == pytest.approx(base["J"][0], rel=1e-6) and tiny["J"][0] != base["J"][0]
    assert abs(big["J"][0] / base["J"][0] - 1) > 1e-4


@pytest.mark.slow
def test_state_dependent_sample_uses_its_simulator():
    """A varied constant Delta is the plant's: the sample equals the scenario's Simulator with that Delta."""
    import dataclasses

    mf = es.load_model_file(SD)
    res = es.design(mf.system, mf.design)
    runner = CampaignRunner(res, es.Campaign(scenario="paper", vary={"delta": Fixed([-2.0, -1.5])}))
    assert "implicit_sign" in runner.how
    rec = runner.run(0).record
    scen = dataclasses.replace(mf.design.scenarios[0], delta=(-2.0, -1.5), iterations=5)
    sim = Simulator(res, scen).run(5, progress=False)
    m = compute_metrics(res, sim)
    np.testing.assert_allclose(rec["J"][:5], sim.J, rtol=1e-12)
    np.testing.assert_allclose(rec["estimate_error"][:5], m.estimate_error, rtol=1e-12)
    assert sim.J[0] != pytest.approx(Simulator(res, mf.design.scenarios[0]).run(1, progress=False).J[0], rel=1e-3)


# -- engines, storage, resume, killed workers ---------------------------------------------------------------------
N, CS = 24, 3


def _run(tv, folder, engine="local", workers=1, resume=False, on_chunk=None, cs=CS):
    mf, res = tv
    camp = mf.design.campaigns[0]
    key = _fingerprint(TV, camp, N, cs)
    factory = _Factory(TV, camp.name, key)
    engines.runner_for(factory, built=CampaignRunner(res, camp))
    store = engines.CampaignStore(folder, {"fingerprint": key, "chunk_size": cs}, resume)
    return engines.run_chunks(factory, store, engines.Chunking(N, cs), engine=engine, workers=workers,
                              progress=False, on_chunk=on_chunk)


def _js(records) -> str:
    """The records as JSON (their series are array('d') in the driver), to compare bit for bit."""
    return json.dumps(records, default=list)


def _lines(folder):
    with open(os.path.join(folder, engines.RESULTS)) as fh:
        return [json.loads(line)["chunk"] for line in fh]


@pytest.fixture(scope="module")
def reference(tv, tmp_path_factory):
    return _js(_run(tv, str(tmp_path_factory.mktemp("ref") / "w")))


@pytest.mark.slow
def test_engines_workers_and_chunks_give_identical_records(tv, tmp_path, reference):
    assert len(json.loads(reference)) == N
    assert _js(_run(tv, str(tmp_path / "a"), workers=2)) == reference
    assert _js(_run(tv, str(tmp_path / "b"), workers=2, cs=5)) == reference
    assert _js(_run(tv, str(tmp_path / "c"), engine="dask-local", workers=2)) == reference


@pytest.mark.slow
def test_resume_after_an_interrupted_driver(tv, tmp_path, reference):
    folder = str(tmp_path / "w")
    seen = []

    def stop(c):
        seen.append(c)
        if len(seen) == 3:
            raise KeyboardInterrupt  # SIGINT between chunks

    with pytest.raises(engines.CampaignInterrupted, match="--resume"):
        _run(tv, folder, workers=2, on_chunk=stop)
    first = _lines(folder)
    assert len(first) == 3
    with open(os.path.join(folder, engines.RESULTS), "a") as fh:
        fh.write('{"chunk": 99, "records": [{"ind')  # a line cut short by a kill
    computed = []
    assert _js(_run(tv, folder, workers=2, resume=True, on_chunk=computed.append)) == reference
    assert sorted(computed) == sorted(set(range(N // CS)) - set(first))  # no chunk computed twice
    lines = _lines(folder)
    assert sorted(lines) == list(range(N // CS)) and len(lines) == len(set(lines))


def _children(pid):
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as fh:
            out += [int(c) for c in fh.read().split()]
    return out


@pytest.mark.slow
def test_a_killed_local_worker_has_its_chunk_retried(tv, tmp_path, reference):
    folder = str(tmp_path / "w")
    killed = []

    def kill(c):
        if not killed:
            victim = _children(os.getpid())[-1]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    assert _js(_run(tv, folder, workers=2, on_chunk=kill)) == reference
    lines = _lines(folder)
    assert killed and sorted(lines) == list(range(N // CS))


@pytest.mark.slow
def test_a_killed_dask_worker_has_its_chunk_retried(tv, tmp_path, reference):
    folder = str(tmp_path / "w")
    killed = []

    def kill(c):  # a worker process: a child spawned by the nanny (not the resource tracker)
        if not killed:
            workers = [ch for ch in _children(os.getpid()) if b"spawn_main" in open(f"/proc/{ch}/cmdline", "rb").read()]
            os.kill(workers[0], signal.SIGKILL)
            killed.append(workers[0])

    assert _js(_run(tv, folder, engine="dask-local", workers=2, on_chunk=kill)) == reference
    lines = _lines(folder)
    assert killed and sorted(lines) == list(range(N // CS))


def test_resume_refuses_a_changed_campaign(tv, tmp_path):
    folder = str(tmp_path / "w")
    engines.CampaignStore(folder, {"fingerprint": "a", "samples": 3}, False).close()
    with pytest.raises(DesignError, match="changed since it started"):
        engines.CampaignStore(folder, {"fingerprint": "b", "samples": 4}, True)


# -- the whole command: report statistics against the stored results, a re-run sample -----------------------------
@pytest.mark.slow
def test_campaign_folder_statistics_and_rerun(tmp_path):
    out = str(tmp_path / "camp")
    [o] = run_campaigns(TV, samples=16, out=out, workers=2, progress=False)
    files = set(os.listdir(out))
    assert {"report.md", "report.json", "results.jsonl", "run.json", "bands.png"} <= files
    assert not os.path.exists(out + ".partial")
    with open(os.path.join(out, "results.jsonl")) as fh:
        recs = [json.loads(line) for line in fh]
    assert [r["index"] for r in recs] == list(range(16))
    passed = sum(r["passed"] for r in recs)
    assert o.passed == passed and o.samples == 16
    with open(os.path.join(out, "report.json")) as fh:
        st = json.load(fh)["statistics"]
    assert st["passed"] == passed and st["samples"] == 16  # the report's statistics against the stored records
    last = np.array([r["J"][-1] for r in recs])
    for p in (5, 50, 95):
        assert st["bands"]["J"][f"p{p}"][-1] == pytest.approx(np.percentile(last, p), rel=1e-5)
    assert st["worst"][0]["index"] in [r["index"] for r in recs if not r["passed"]] or all(r["passed"] for r in recs)
    md = open(os.path.join(out, "report.md")).read()
    assert f"{passed} of 16 samples pass" in md
    [one] = run_campaigns(TV, samples=16, out=out, sample=5, progress=False)
    with open(os.path.join(one.folder, "sample.json")) as fh:
        again = json.load(fh)
    assert again["record"]["J"] == recs[5]["J"]  # bit for bit: the same sample
    shutil.rmtree(one.folder)


# -- the command line: Ctrl-C, --resume, errors --------------------------------------------------------------------
CLI = [sys.executable, "-c", "import sys; from esiac_cli.main import main; sys.exit(main())"]


@pytest.mark.slow
def test_ctrl_c_leaves_a_resumable_folder_and_resume_finishes_it(tmp_path):
    out = str(tmp_path / "camp")
    args = CLI + [TV, "--campaign", "--samples", "48", "--chunk-size", "2", "--workers", "2", "--campaign-out", out]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    results = os.path.join(out + ".partial", engines.RESULTS)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(results) and len(open(results).read().splitlines()) >= 2:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the driver and its workers
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "--resume" in err and len(err.strip().splitlines()) == 1, err
    assert not os.path.exists(out) and os.path.isdir(out + ".partial")
    kept = _lines(out + ".partial")
    assert 2 <= len(kept) < 24
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "add --resume" in again.stderr
    done = subprocess.run(args + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert not os.path.exists(out + ".partial")
    straight = str(tmp_path / "straight")
    run_campaigns(TV, samples=48, out=straight, workers=1, progress=False)
    with open(os.path.join(out, "results.jsonl"), "rb") as a, open(os.path.join(straight, "results.jsonl"), "rb") as b:
        assert a.read() == b.read()
    assert open(os.path.join(out, "report.md")).read() == open(os.path.join(straight, "report.md")).read()


@pytest.mark.parametrize("extra, code, match", [
    (["--campaign", "nope"], 1, "no campaign 'nope' (the design has robustness)"),
    (["--campaign", "--resume"], 1, "nothing to resume"),
    (["--campaign", "--samples", "0"], 2, "--samples must be a positive integer"),
    (["--samples", "3"], 2, "go with --campaign"),
    (["--campaign", "--verify"], 2, "--campaign runs alone"),
    (["--campaign", "--dask", "local:x"], 1, "positive worker count"),
])
def test_campaign_errors_are_one_line(tmp_path, extra, code, match):
    r = subprocess.run(CLI + [TV] + extra + ["--campaign-out", str(tmp_path / "c")] if "--campaign" in extra else
                       CLI + [TV] + extra, capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert r.returncode == code, r.stderr
    assert match in r.stderr and len(r.stderr.strip().splitlines()) == 1 if code == 1 else match in r.stderr
    assert not os.path.exists(tmp_path / "c")
