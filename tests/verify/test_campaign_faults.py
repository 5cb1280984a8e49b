"""Campaigns that cannot fit, and engines that fail: one line naming the cause, nothing half-written, nothing left
that blocks the next run, and what was computed kept for --resume (issue 27)."""

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

import esiac_sym as es
from esiac_sym.errors import CodegenError, DesignError
from esiac_sym.verify.campaigns import budget, engines
from esiac_sym.verify.campaigns.sample import CampaignRunner
from esiac_sym.workflow import campaigns as wf
from esiac_sym.workflow.campaigns import _Factory, _fingerprint, run_campaigns

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TV = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
CLI = [sys.executable, "-c", "import sys; from esiac_cli.main import main; sys.exit(main())"]
N, CS = 12, 3


@pytest.fixture(scope="module")
def tv():
    mf = es.load_model_file(TV)
    return mf, es.design(mf.system, mf.design)


def _run(tv, folder, engine="local", workers=1, resume=False, on_chunk=None, address=None, n=N):
    mf, res = tv
    camp = mf.design.campaigns[0]
    key = _fingerprint(TV, camp, n, CS)
    factory = _Factory(TV, camp.name, key)
    engines.runner_for(factory, built=CampaignRunner(res, camp))
    store = engines.CampaignStore(folder, {"fingerprint": key, "chunk_size": CS}, resume)
    return engines.run_chunks(factory, store, engines.Chunking(n, CS), engine=engine, address=address,
                              workers=workers, progress=False, on_chunk=on_chunk)


def _js(records) -> str:
    return json.dumps(records, default=list)


@pytest.fixture(scope="module")
def reference(tv, tmp_path_factory):
    return _js(_run(tv, str(tmp_path_factory.mktemp("ref") / "w")))


def _chunks(folder):
    with open(os.path.join(folder, engines.RESULTS)) as fh:
        return sorted(json.loads(line)["chunk"] for line in fh if line.endswith("}\n"))


# -- sizes: refused before the design, in one line -------------------------------------------------------------------
def test_sample_bytes_cover_what_a_run_holds_and_stores(tv, tmp_path):
    """The estimate against real runs of the example's campaign: the memory the driver keeps per extra sample
    (traced by tracemalloc: Python and NumPy objects; 4 N samples against N, so fixed costs cancel) and the
    bytes results.jsonl takes per sample, which the report writes once more."""
    import gc
    import tracemalloc

    mf, _ = tv
    camp = mf.design.campaigns[0]
    iterations = next(s for s in mf.design.scenarios if s.name == camp.scenario).iterations
    mem, disk = budget.sample_bytes(iterations, len(camp.vary))
    _run(tv, str(tmp_path / "warm"))  # imports and caches outside the measurement
    gc.collect()
    held = {}
    for n in (N, 4 * N):
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            records = _run(tv, str(tmp_path / f"w{n}"), n=n)
            gc.collect()
            held[n] = tracemalloc.get_traced_memory()[0] - base
        finally:
            tracemalloc.stop()
        assert len(records) == n
        del records
    per_sample = (held[4 * N] - held[N]) / (3 * N)
    stored = os.path.getsize(tmp_path / f"w{N}" / engines.RESULTS) / N
    assert 0 < per_sample < mem, (per_sample, mem)
    assert stored < disk / 2 < 3 * stored, (stored, disk)  # the estimate holds with margin, and not wildly above
    assert budget.sample_bytes(10 * iterations, len(camp.vary))[1] > 3 * disk  # grows with the iterations


def test_check_budget_names_the_count_the_need_and_what_there_is(tmp_path):
    with pytest.raises(DesignError, match=r"^m\.py: campaign c: 1000000 samples of 100 iterations need about 13.4 "
                                          r"GB of memory \(13.4 KB a sample\) and 1 GB is available: at most "
                                          r"59523 samples fit \(--samples N\)$"):
        budget.check_budget("m.py: campaign c", 10**6, 100, 4, str(tmp_path), memory=10**9, disk=10**15)
    with pytest.raises(DesignError, match=r"of disk .* and 100 MB is free under .*: at most \d+ samples fit"):
        budget.check_budget("m.py: campaign c", 10**5, 100, 4, str(tmp_path / "not" / "yet"), memory=10**12,
                            disk=10**8)
    assert budget.check_budget("m", 10, 100, 4, str(tmp_path), memory=10**9, disk=10**9)[0] == \
        10 * budget.sample_bytes(100, 4)[0]
    assert budget.free_disk(str(tmp_path / "a" / "b")) > 0
    mem = budget.available_memory()
    assert mem is None or mem > 0


GRID_MODEL = """
import dataclasses
import runpy

ns = runpy.run_path({tv!r})
es, system, base = ns["es"], ns["system"], ns["CAMPAIGNS"][0]
grid = es.Grid([float(v) for v in range(1000)])  # four of them: 1e12 points
design = dataclasses.replace(ns["design"], campaigns=[es.Campaign(
    name="huge", scenario="paper", plant=base.plant, delta=base.delta,
    vary={{"plant.m1": grid, "plant.m2": grid, "plant.l1": grid, "plant.l2": grid}})])
"""


@pytest.mark.parametrize("how", ["grid", "samples"])
def test_a_campaign_that_cannot_fit_is_refused_before_the_design(tmp_path, monkeypatch, how):
    """A Grid of 1e12 points, or --samples 1e12, ran 15-20 s into a MemoryError and left a .partial folder."""
    model = tmp_path / "huge.py"
    model.write_text(GRID_MODEL.format(tv=TV))
    path, samples = (str(model), None) if how == "grid" else (TV, 10**12)
    monkeypatch.setattr(wf, "design", lambda *a, **k: pytest.fail("designed before the size was checked"))
    out = tmp_path / "c"
    with pytest.raises(DesignError, match=r": 1000000000000 samples of 100 iterations need about .* TB of memory "
                                          r"\(.* a sample\) and .* is available: at most \d+ samples fit"):
        run_campaigns(path, samples=samples, out=str(out), progress=False)
    assert sorted(os.listdir(tmp_path)) == ["huge.py"] + (["__pycache__"] if (tmp_path / "__pycache__").exists()
                                                          else [])


@pytest.mark.parametrize("extra, match", [
    (["--samples", "4", "--sample", "99"], "campaign robustness has 4 samples (0 to 3): --sample 99 is not one of "
                                           "them (--samples 100 --sample 99 runs it as part of a larger campaign)"),
    (["--sample", "256"], "campaign robustness has 256 samples (0 to 255): --sample 256 is not one of them"),
    (["--samples", "1000000000000"], "1000000000000 samples of 100 iterations need about"),
])
def test_cli_refuses_what_is_not_in_the_campaign_in_one_line(tmp_path, extra, match):
    out = tmp_path / "c"
    r = subprocess.run(CLI + [TV, "--campaign", "--campaign-out", str(out)] + extra, capture_output=True, text=True,
                       timeout=300, cwd=str(tmp_path), check=False)
    assert r.returncode == 1, r.stderr
    assert match in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert os.listdir(tmp_path) == []  # no campaign_<name>_sample_99/, no .partial


# -- engines that fail -------------------------------------------------------------------------------------------------
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_leaves_nothing_behind(tv, tmp_path, monkeypatch, reference):
    """The next plain run starts: no "an interrupted run ... add --resume" for a run that computed nothing."""
    monkeypatch.setattr(engines, "CONNECT_TIMEOUT", 2)  # 30 s by default
    folder = str(tmp_path / "w")
    with pytest.raises(engines.CampaignEngineError, match=r"--dask tcp://127.0.0.1:\d+: cannot reach the scheduler "
                                                          r"\(.*\); nothing is kept: run again$"):
        _run(tv, folder, engine="dask", address=f"tcp://127.0.0.1:{_free_port()}")
    assert not os.path.exists(folder)
    assert _js(_run(tv, folder)) == reference


class _NeverStarts:
    calls = 0

    def __init__(self, *args, **kwargs):
        type(self).calls += 1
        raise RuntimeError("Nanny failed to start.")


def test_a_cluster_that_does_not_start_is_one_line_and_leaves_nothing(tv, tmp_path, monkeypatch):
    import distributed

    _NeverStarts.calls = 0
    monkeypatch.setattr(distributed, "LocalCluster", _NeverStarts)
    folder = str(tmp_path / "w")
    with pytest.raises(engines.CampaignEngineError, match=r"^--dask local:2: the Dask LocalCluster did not start, 2 "
                                                          r"times \(RuntimeError: Nanny failed to start.\); nothing is "
                                                          r"kept: run again$"):
        _run(tv, folder, engine="dask-local", workers=2)
    assert _NeverStarts.calls == engines.CLUSTER_TRIES and not os.path.exists(folder)


@pytest.mark.slow
def test_a_worker_killed_while_the_cluster_starts_is_retried(tv, tmp_path, monkeypatch, reference):
    """The real failure: a worker process SIGKILLed while the LocalCluster starts ("Nanny failed to start")."""
    import distributed

    real, tries = distributed.LocalCluster, []

    def first_start_loses_a_worker(*args, **kwargs):
        tries.append(1)
        if len(tries) > 1:
            return real(*args, **kwargs)
        import threading

        def kill():  # the first worker process the nanny spawns
            deadline = time.time() + 30
            while time.time() < deadline:
                for pid in _children(os.getpid()):
                    with open(f"/proc/{pid}/cmdline", "rb") as fh:
                        if b"spawn_main" in fh.read():
                            os.kill(pid, signal.SIGKILL)
                            return
                time.sleep(0.005)

        threading.Thread(target=kill, daemon=True).start()
        return real(*args, **kwargs)

    monkeypatch.setattr(distributed, "LocalCluster", first_start_loses_a_worker)
    assert _js(_run(tv, str(tmp_path / "w"), engine="dask-local", workers=2)) == reference
    assert len(tries) in (1, 2)  # started again (2), or the nanny restarted the worker in time (1)


def _children(pid):
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                out += [int(c) for c in fh.read().split()]
        except OSError:
            pass
    return out


@pytest.mark.slow
def test_a_scheduler_that_goes_away_mid_run_fails_no_sample(tv, tmp_path, reference):
    """Its chunks were recorded as failed samples and a report written with exit 0 (47.9 % "passed"); now the run
    stops in one line, keeps what finished, and --resume (here on local processes) gives the same records."""
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT] + sys.path))
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                               "--nthreads", "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    folder = str(tmp_path / "w")
    try:
        seen = []

        def stop_the_scheduler(c):
            seen.append(c)
            if len(seen) == 2:
                os.killpg(sched.pid, signal.SIGKILL)
                sched.wait()

        with pytest.raises(engines.CampaignEngineError, match=r"the scheduler went away \(.*\) after \d+ of 4 chunks; "
                                                              r"the \d of 4 chunks stored are kept in .*: run again "
                                                              r"with --resume to finish$"):
            _run(tv, folder, engine="dask", address=f"tcp://127.0.0.1:{port}", on_chunk=stop_the_scheduler)
    finally:
        for p in (sched, worker):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
    kept = _chunks(folder)
    assert 2 <= len(kept) < 4
    records = json.loads(_js(_run(tv, folder, resume=True)))
    assert not any(r["failure"] == "fault" for r in records)
    assert _js(records) == reference


@pytest.mark.parametrize("which", [0, 1])
def test_an_idle_worker_killed_after_the_last_chunk_does_not_hang_the_run(tv, tmp_path, reference, which):
    """Found by the engine-fault fuzzer (long mode): a worker SIGKILLed while it waited for work held the call
    queue's lock, and the pool's graceful shutdown (its manager thread seeing the shutdown before the death)
    waited forever for the other worker. One of the two idle workers holds that lock; killing each in turn covers
    it. An alarm turns a hang into a failure."""
    seen = []

    def kill_one(c):
        seen.append(c)
        if len(seen) == N // CS:  # every chunk stored: both workers idle in the call queue
            time.sleep(0.2)
            kids = sorted(_children(os.getpid()))
            os.kill(kids[which], signal.SIGKILL)  # and at once on to the pool's shutdown, as the fuzzer's run did

    def hung(*_):
        raise TimeoutError("the local pool did not shut down within 60 s")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(60)
    try:
        got = _run(tv, str(tmp_path / "w"), workers=2, on_chunk=kill_one)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert _js(got) == reference


class _FullDisk:
    """A file that takes ``room`` lines, then fails as a full disk does (ENOSPC), the last line half-written."""

    def __init__(self, fh, room):
        self.fh, self.room = fh, room
        self.closed = False

    def write(self, text):
        if self.room == 0:
            self.fh.write(text[: len(text) // 2])
            self.fh.flush()
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= 1
        return self.fh.write(text)

    def __getattr__(self, name):
        return getattr(self.fh, name)

    def close(self):
        self.closed = True
        self.fh.close()


@pytest.mark.parametrize("room", [0, 2])
def test_a_full_disk_while_chunks_are_stored(tv, tmp_path, monkeypatch, reference, room):
    """One line naming the file and the reason; with chunks stored, --resume drops the half line and finishes."""
    real_init = engines.CampaignStore.__init__

    def init(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        self._fh = _FullDisk(self._fh, room)

    monkeypatch.setattr(engines.CampaignStore, "__init__", init)
    folder = str(tmp_path / "w")
    tail = r"nothing is kept: run again$" if room == 0 else r"the 2 of 4 chunks stored are kept in .*: run again " \
                                                             r"with --resume to finish$"
    with pytest.raises(engines.CampaignEngineError, match=r"results.jsonl: cannot store chunk \d \(No space left on "
                                                          r"device\); " + tail):
        _run(tv, folder)
    monkeypatch.setattr(engines.CampaignStore, "__init__", real_init)
    if room == 0:
        assert not os.path.exists(folder)
        assert _js(_run(tv, folder)) == reference
    else:
        assert len(_chunks(folder)) == 2
        assert _js(_run(tv, folder, resume=True)) == reference


@pytest.mark.slow
def test_a_report_that_cannot_be_written_keeps_every_sample_for_resume(tmp_path, monkeypatch):
    out = str(tmp_path / "camp")
    real = wf.write_folder

    def full(*args, **kwargs):
        raise CodegenError(f"{out}: cannot write the output (No space left on device)")

    monkeypatch.setattr(wf, "write_folder", full)
    with pytest.raises(CodegenError, match=r"No space left on device\); every sample is stored in .*camp.partial: "
                                           r"run again with --resume to write the report$"):
        run_campaigns(TV, samples=6, out=out, workers=1, progress=False)
    assert not os.path.exists(out) and os.path.isdir(out + ".partial")
    monkeypatch.setattr(wf, "write_folder", real)
    [o] = run_campaigns(TV, samples=6, out=out, workers=1, progress=False, resume=True)
    assert o.samples == 6 and os.path.isfile(os.path.join(out, "report.md")) and not os.path.exists(out + ".partial")
