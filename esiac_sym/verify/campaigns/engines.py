"""Verification stage: a campaign's samples run in chunks, on local processes or a Dask cluster, and stored as they
arrive.

Samples go in chunks of ``chunk_size`` (chunk ``c`` holds samples
``c * chunk_size`` to ``(c + 1) * chunk_size - 1``). A worker builds the
campaign's :class:`~esiac_sym.verify.campaigns.sample.CampaignRunner` once (the
``factory``, a picklable callable, is called once per process) and runs its
chunks. Each finished chunk is appended by the driver, as one line of JSON, to
``results.jsonl`` in the work folder and flushed to disk, so nothing finished is
lost:

* ``resume=True`` reads the folder, drops a line cut short by a kill, and
  computes only the chunks that are missing;
* a worker process that dies has its chunks run again (up to ``retries``
  times; then the chunk's samples are recorded as failed with the reason) and a
  chunk is stored once: a line for a chunk already stored is never written;
* SIGINT stops the workers and leaves the folder resumable
  (:class:`CampaignInterrupted`);
* an engine that fails (a Dask scheduler that cannot be reached or goes away,
  a ``LocalCluster`` that does not start twice in a row) or a chunk that cannot
  be stored (a full disk) ends the run with one line
  (:class:`CampaignEngineError`) and leaves the folder resumable; the samples
  of a lost scheduler are never recorded as failed: only a worker that dies
  running a chunk, ``retries`` times, fails its samples;
* a work folder that holds no chunk when the run ends early is removed: there
  is nothing to resume, and the next run starts afresh.

Engines: ``"local"`` (``workers`` forked processes, or the driver itself for
one worker; the runner is built in the driver before the fork) and
``"dask"`` (an existing ``dask.distributed`` scheduler address, or
``"local[:W]"`` for a ``LocalCluster`` of W single-threaded worker processes).
A sample's record depends only on the campaign and its index, so every engine,
worker count and chunk size gives the same records, bit for bit.
"""

from __future__ import annotations

import json
import logging
from array import array
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from ...errors import DesignError, SimulationError

__all__ = ["Chunking", "CampaignStore", "CampaignInterrupted", "CampaignEngineError", "run_chunks", "parse_engine",
           "RESULTS", "SPEC", "RETRIES", "run_chunk", "runner_for"]

_log = logging.getLogger(__name__)

#: The results file of a campaign's work folder and its description.
RESULTS, SPEC = "results.jsonl", "campaign.json"
#: How often a chunk whose worker died is run again before its samples are recorded as failed.
RETRIES = 2
_RUNNERS: Dict[str, object] = {}  # per process: factory key -> CampaignRunner


class CampaignInterrupted(SimulationError):
    """SIGINT during a campaign: the finished chunks are stored and ``--resume`` continues."""


class CampaignEngineError(SimulationError):
    """The campaign's engine failed (scheduler lost or unreachable, cluster not started, chunk not stored): the
    finished chunks are stored and ``--resume`` continues."""


@dataclass(frozen=True)
class Chunking:
    samples: int
    chunk_size: int

    @property
    def chunks(self) -> int:
        return -(-self.samples // self.chunk_size)

    def bounds(self, c: int) -> Tuple[int, int]:
        return c * self.chunk_size, min((c + 1) * self.chunk_size, self.samples)


def parse_engine(engine: Optional[str], workers: Optional[int]) -> Tuple[str, Optional[str], int]:
    """``(kind, address, workers)`` of ``None`` (local processes), ``"local[:W]"`` or a scheduler address.

    Raises
    ------
    DesignError
        A malformed ``local:W``.
    """
    from ...artifacts import available_cores

    if engine is None:
        return "local", None, workers or available_cores()
    if engine == "local" or engine.startswith("local:"):
        w = engine.partition(":")[2]
        if w and (not w.isdigit() or int(w) < 1):
            raise DesignError(f"--dask local:W needs a positive worker count, got {w!r}")
        return "dask-local", None, int(w) if w else (workers or available_cores())
    return "dask", engine, workers or 0


class CampaignStore:
    """The work folder: ``campaign.json`` (what the chunks belong to) and ``results.jsonl`` (one line per chunk)."""

    def __init__(self, folder: str, spec: dict, resume: bool):
        self.folder = folder
        self.path = os.path.join(folder, RESULTS)
        self.done: Dict[int, list] = {}
        spec_path = os.path.join(folder, SPEC)
        if resume:
            if not os.path.isfile(spec_path):
                raise DesignError(f"{folder}: nothing to resume (no {SPEC}); run without --resume")
            with open(spec_path, encoding="utf-8") as fh:
                old = json.load(fh)
            if old.get("fingerprint") != spec["fingerprint"]:
                diff = ", ".join(k for k in spec if k != "fingerprint" and old.get(k) != spec[k]) or "the model file"
                raise DesignError(f"{folder}: the campaign changed since it started ({diff}); it cannot be resumed: "
                                  "delete the folder or run it again")
            self._read()
        else:
            try:
                os.makedirs(folder, exist_ok=True)
                tmp = spec_path + ".tmp"
                with open(tmp, "w", encoding="utf-8") as fh:
                    json.dump(spec, fh, indent=1, sort_keys=True)
                os.replace(tmp, spec_path)
                open(self.path, "w").close()
            except OSError as exc:
                self.discard()
                raise CampaignEngineError(f"{folder}: cannot make the campaign's work folder "
                                          f"({exc.strerror or exc})") from None
        self._fh = open(self.path, "a", encoding="utf-8")

    def _read(self) -> None:
        good = 0
        if os.path.exists(self.path):
            with open(self.path, "rb") as fh:
                data = fh.read()
            for raw in data.split(b"\n"):
                if not raw.endswith(b"}"):
                    break  # a line cut short by a kill: it and anything after it is dropped
                try:
                    line = json.loads(raw)
                except ValueError:
                    break
                self.done.setdefault(int(line["chunk"]), [_compact(r) for r in line["records"]])
                good += len(raw) + 1
            if good < len(data):
                _log.warning("%s: dropped %d bytes of an unfinished line", self.path, len(data) - good)
                with open(self.path, "r+b") as fh:
                    fh.truncate(good)

    def add(self, chunk: int, records: list) -> bool:
        """Append a finished chunk (once: False when it is already stored)."""
        if chunk in self.done:
            return False
        line = json.dumps({"chunk": chunk, "records": records}, separators=(",", ":"), allow_nan=True)
        try:
            self._fh.write(line + "\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as exc:  # a full disk: the line may be cut short; resume drops it
            raise CampaignEngineError(f"{self.path}: cannot store chunk {chunk} ({exc.strerror or exc})") from None
        self.done[chunk] = [_compact(r) for r in records]
        return True

    def discard(self) -> bool:
        """Remove the work folder when it holds no chunk (nothing to resume); True if it was removed."""
        if self.done:
            return False
        fh = getattr(self, "_fh", None)
        if fh is not None and not fh.closed:
            try:
                fh.close()
            except OSError:
                pass
        import shutil

        shutil.rmtree(self.folder, ignore_errors=True)
        return not os.path.exists(self.folder)

    def write_sorted(self, path: str) -> None:
        """Write the stored records to ``path``, one JSON line per sample in index order (a chunk at a time)."""
        where = []
        with open(self.path, "rb") as fh:
            offset = 0
            for raw in fh:
                if raw.endswith(b"}\n"):
                    where.append((json.loads(raw[:raw.index(b",")] + b"}")["chunk"], offset, len(raw)))
                offset += len(raw)
            with open(path, "w", encoding="utf-8", newline="\n") as out:
                seen = set()
                for chunk, off, size in sorted(where):
                    if chunk in seen:
                        continue
                    seen.add(chunk)
                    fh.seek(off)
                    for rec in sorted(json.loads(fh.read(size))["records"], key=lambda r: r["index"]):
                        out.write(json.dumps(rec, separators=(",", ":"), allow_nan=True) + "\n")

    def close(self) -> None:
        try:
            self._fh.close()
        except OSError:  # the last flush on a full disk: add() has said so
            pass

    def records(self) -> List[dict]:
        """The stored records by sample index (series as ``array('d')``)."""
        return sorted((r for recs in self.done.values() for r in recs), key=lambda r: r["index"])


def _compact(record: dict) -> dict:
    """``record`` with its per-iteration series as ``array('d')`` (8 bytes a value, not a Python float's 32)."""
    out = dict(record)
    for key in ("J", "estimate_error", "iss_worst"):
        out[key] = array("d", record[key])
    return out


def runner_for(factory, built=None):
    """The runner of ``factory`` in this process (built on first use; ``built``: one the caller has)."""
    key = factory.key
    if built is not None:
        _RUNNERS[key] = built
    if key not in _RUNNERS:
        _RUNNERS[key] = factory()
    return _RUNNERS[key]


def run_chunk(factory, lo: int, hi: int) -> list:
    """The records of samples ``lo`` to ``hi - 1`` (in a worker; the runner is built once per process)."""
    runner = runner_for(factory)
    return [runner.run(i).record for i in range(lo, hi)]


def _died(chunking: Chunking, c: int, why: str, factory) -> list:
    lo, hi = chunking.bounds(c)
    runner = _RUNNERS.get(factory.key)
    out = []
    for i in range(lo, hi):
        params = runner.params(runner.values(i)) if runner is not None else {}
        out.append({"index": i, "params": params, "iterations": 0, "J": [], "estimate_error": [], "iss_worst": [],
                    "iss_worst_margin": None, "converged_at": None, "final_error": None, "final_J": None,
                    "passed": False, "failure": "fault", "fault": why, "checks": []})
    return out


def _progress(total: int, done_records: list, show: Optional[bool]):
    show = sys.stderr.isatty() if show is None else show
    if not show:
        return None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="sample", desc="campaign", leave=False)
    bar.update(len(done_records))
    return bar


def _update(bar, records: list, passed: List[int]) -> None:
    passed[0] += sum(1 for r in records if r["passed"])
    passed[1] += len(records)
    if bar is not None:
        bar.update(len(records))
        bar.set_postfix_str(f"pass {100 * passed[0] / max(passed[1], 1):.1f} %")


def run_chunks(factory: Callable, store: CampaignStore, chunking: Chunking, engine: str = "local",
               address: Optional[str] = None, workers: int = 1, progress: Optional[bool] = None,
               on_chunk: Optional[Callable[[int], None]] = None) -> List[dict]:
    """Run the chunks ``store`` does not hold and return every record, sorted by sample index.

    ``factory()`` builds the runner (``factory.key`` names it); ``on_chunk(c)`` is called after chunk ``c``
    is stored. Raises :class:`CampaignInterrupted` on SIGINT (the stored chunks stay).
    """
    todo = [c for c in range(chunking.chunks) if c not in store.done]
    done_records = store.records()
    bar = _progress(chunking.samples, done_records, progress)
    passed = [sum(1 for r in done_records if r["passed"]), len(done_records)]

    def stored(c, records):
        if store.add(c, records):
            _update(bar, records, passed)
            if on_chunk is not None:
                on_chunk(c)

    try:
        if not todo:
            pass
        elif engine == "local":
            _local(factory, chunking, todo, workers, stored)
        else:
            _dask(factory, chunking, todo, engine, address, workers, stored)
    except KeyboardInterrupt:
        store.close()
        if store.discard():
            raise CampaignInterrupted("interrupted before any chunk finished: nothing is kept; run again") from None
        raise CampaignInterrupted(f"interrupted: {len(store.done)} of {chunking.chunks} chunks are stored in "
                                  f"{store.folder}; run again with --resume to finish") from None
    except CampaignEngineError as exc:
        store.close()
        if store.discard():  # nothing computed: nothing left that makes the next run ask for --resume
            raise CampaignEngineError(f"{exc}; nothing is kept: run again") from None
        raise CampaignEngineError(f"{exc}; the {len(store.done)} of {chunking.chunks} chunks stored are kept in "
                                  f"{store.folder}: run again with --resume to finish") from None
    except BaseException:
        store.close()
        store.discard()
        raise
    finally:
        if bar is not None:
            bar.close()
        store.close()
    return store.records()


def _local(factory, chunking: Chunking, todo: Sequence[int], workers: int, stored) -> None:
    runner_for(factory)  # built once, in the driver: forked workers inherit it compiled
    if workers <= 1:
        for c in todo:
            stored(c, run_chunk(factory, *chunking.bounds(c)))
        return
    import multiprocessing as mp

    tries = {c: 0 for c in todo}
    pending = list(todo)
    while pending:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"))
        try:
            futures = {pool.submit(run_chunk, factory, *chunking.bounds(c)): c for c in pending}
            broken = False
            while futures:
                finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in finished:
                    c = futures.pop(fut)
                    try:
                        stored(c, fut.result())
                    except BrokenProcessPool:
                        broken = True
                        futures[fut] = c
                if broken:
                    break
            if broken:
                for fut, c in list(futures.items()):  # chunks that finished before the pool broke are kept
                    if fut.done() and not fut.cancelled() and fut.exception() is None:
                        stored(c, fut.result())
                        futures.pop(fut)
        finally:
            # The workers stop now, on success too: an idle worker killed while it waits for work holds the call
            # queue's lock, and a graceful shutdown then waits forever for the other worker, which cannot take it
            # (CPython's ProcessPoolExecutor notices a dead worker only while work is pending). On SIGINT or a
            # chunk that cannot be stored the workers must not finish their chunks either.
            _kill(pool)
            pool.shutdown(wait=True, cancel_futures=True)
        pending = [c for c in futures.values()] if broken else []
        for c in pending:
            tries[c] += 1
        for c in [c for c in pending if tries[c] > RETRIES]:
            stored(c, _died(chunking, c, f"the worker process died {tries[c]} times running this sample's chunk",
                            factory))
        pending = [c for c in pending if tries[c] <= RETRIES]
        if pending:
            _log.warning("a worker process died: %d chunk(s) run again on a new pool", len(pending))


def _kill(pool) -> None:
    """Stop a pool's worker processes now (ProcessPoolExecutor has no public call for it: its ``_processes``)."""
    for p in list(getattr(pool, "_processes", {}).values()):
        p.kill()


#: Seconds to reach a Dask scheduler (Dask retries a refused connection until then).
CONNECT_TIMEOUT = 30
#: Tries to start a Dask ``LocalCluster`` (a worker killed while the cluster starts fails the start).
CLUSTER_TRIES = 2


def _dask(factory, chunking: Chunking, todo: Sequence[int], engine: str, address: Optional[str], workers: int,
          stored) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise DesignError("--dask needs dask.distributed: pip install 'esiac_sym[campaign]'") from None
    # Dask's own log lines (cluster start, workers, close, and the tracebacks of a lost connection) are not ours to
    # print: every failure of the engine is said here in one line
    names = {"distributed", "tornado", "asyncio"} | {n for n in logging.root.manager.loggerDict
                                                     if n.startswith(("distributed.", "tornado."))}
    quiet = [logging.getLogger(n) for n in sorted(names)]  # Dask's configuration sets levels on its children too
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        _dask_run(Client, LocalCluster, as_completed, KilledWorker, FutureCancelledError, factory, chunking, todo,
                  engine, address, workers, stored)
    finally:
        for lg, level in zip(quiet, levels):
            lg.setLevel(level)


def _local_cluster(LocalCluster, workers: int):
    """A ``LocalCluster`` of ``workers`` single-threaded processes, started up to :data:`CLUSTER_TRIES` times."""
    import dask

    # The campaign's own cluster (an external one keeps its configuration):
    # - Dask starts workers with MALLOC_TRIM_THRESHOLD_ = 64 KiB, so glibc returns memory on (almost) every free;
    #   a 64-sample chunk then took 1.28-1.7 s against 1.17 s in a local process: glibc's default is kept;
    # - the workers' statistical profiler (the task thread's stack every 10 ms) cost about 9 % of a 1200-sample
    #   run on one worker: it is off.
    env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
           if k != "MALLOC_TRIM_THRESHOLD_"}
    why = ""
    for attempt in range(CLUSTER_TRIES):
        try:
            with dask.config.set({"distributed.nanny.pre-spawn-environ": env,
                                  "distributed.worker.profile.enabled": False}):
                # no dashboard; the scheduler's HTTP server (health, metrics) on a free port, not 8787: two
                # campaigns (or a user's cluster) at once do not collide
                return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                    scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=logging.CRITICAL + 1)
        except Exception as exc:  # noqa: BLE001 - Dask raises RuntimeError, OSError, TimeoutError, asyncio's
            why = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
            _log.warning("the Dask LocalCluster did not start (%s)%s", why,
                         "; trying again" if attempt + 1 < CLUSTER_TRIES else "")
    raise CampaignEngineError(f"--dask local:{workers}: the Dask LocalCluster did not start, {CLUSTER_TRIES} times "
                              f"({why})")


def _dask_run(Client, LocalCluster, as_completed, KilledWorker, FutureCancelledError, factory, chunking, todo, engine,
              address, workers, stored) -> None:
    cluster = None
    if engine == "dask-local":
        cluster = _local_cluster(LocalCluster, workers)
        where = f"--dask local:{workers}"
        try:
            client = Client(cluster)
        except Exception as exc:  # noqa: BLE001
            cluster.close()
            raise CampaignEngineError(f"{where}: cannot connect to its own LocalCluster ({type(exc).__name__}: "
                                      f"{exc})") from None
    else:
        where = f"--dask {address}"
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise CampaignEngineError(f"{where}: cannot reach the scheduler ({exc})") from None
    done = [0]
    try:
        futures = {}
        for c in todo:
            lo, hi = chunking.bounds(c)
            fut = client.submit(run_chunk, factory, lo, hi, key=f"esiac-campaign-{factory.key}-{c}", pure=False,
                                retries=RETRIES)
            futures[fut] = c
        for fut in as_completed(list(futures)):
            c = futures[fut]
            try:
                records = fut.result()
            except KilledWorker as exc:  # the chunk's worker died, every retry: its samples fail, with the reason
                stored(c, _died(chunking, c, f"the Dask worker running this sample's chunk died ({type(exc).__name__})",
                                factory))
                done[0] += 1
                continue
            except (FutureCancelledError, OSError, TimeoutError) as exc:  # the scheduler went away (or cancelled)
                reason = getattr(exc, "reason", None) or type(exc).__name__
                raise CampaignEngineError(f"{where}: the scheduler went away ({reason}) after {done[0]} of "
                                          f"{len(todo)} chunks") from None
            stored(c, records)
            done[0] += 1
    finally:
        try:
            client.close(timeout=10)
        except Exception:  # noqa: BLE001 - a client whose scheduler is gone may fail to close; nothing is lost
            pass
        if cluster is not None:
            try:
                cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
