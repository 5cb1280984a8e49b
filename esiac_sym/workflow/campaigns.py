"""A model file's robustness campaigns, run and reported: the command line's ``--campaign``.

:func:`run_campaigns` loads the model file, designs it, and for each campaign
(:class:`esiac_sym.verify.campaigns.spec.Campaign`) runs its samples on the chosen
engine (:mod:`esiac_sym.verify.campaigns.engines`), then writes the campaign's folder,
``reports/<model>/campaign_<campaign>/`` (or ``out``), atomically:
``report.md``, ``report.json`` and the figures
(:mod:`esiac_sym.report.campaign`), ``results.jsonl`` (one sample's record
per line, by index) and ``run.json`` (engine, workers, chunks, wall time: the
one file that differs between engines).

While it runs, the finished chunks go to the work folder ``<folder>.partial/``
(the previous report stays as it was); ``resume`` continues an interrupted run
from there. ``sample=K`` re-runs sample K alone and writes
``<folder>_sample_<K>/`` (its record and report).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from typing import List, Optional

from ..artifacts import check_folder, dumps_json, write_folder
from ..numbers import ROUNDOFF_FLOOR, round_sig
from ..errors import CodegenError, DesignError
from ..modelfile import load_model_file
from ..report.campaign import campaign_files

from ..synthesis.pipeline import design
from ..verify.campaigns import budget, engines
from ..verify.campaigns.sample import CampaignRunner

__all__ = ["CampaignOutcome", "run_campaigns", "campaign_folder"]

_log = logging.getLogger(__name__)
#: Samples per chunk by default: about 32 chunks, 1 to 64 samples each (independent of the workers).
CHUNKS = 32
MAX_CHUNK = 64


@dataclass(frozen=True)
class CampaignOutcome:
    """What one campaign gave: its folder, sample count, passes and the wall time."""

    name: str
    folder: str
    samples: int
    passed: int
    failures: dict
    pass_interval: tuple
    seconds: float
    sample: Optional[int] = None
    engine: str = ""

    def line(self) -> str:
        if self.sample is not None:
            return f"campaign {self.name}, sample {self.sample}: {'passed' if self.passed else 'FAILED'}"
        lo, hi = self.pass_interval
        fails = ", ".join(f"{k} {v}" for k, v in sorted(self.failures.items()) if v) or "none"
        return (f"campaign {self.name}: {self.passed} of {self.samples} samples passed "
                f"({100 * self.passed / self.samples:.1f} %, 95 % interval {100 * lo:.1f} to {100 * hi:.1f} %; "
                f"failures: {fails})")


@dataclass(frozen=True)
class _Factory:
    """Builds a campaign's runner in a worker process from the model file (picklable; called once per process)."""

    model: str
    campaign: str
    key: str

    def __call__(self) -> CampaignRunner:
        mf = load_model_file(self.model)
        result = design(mf.system, mf.design)
        return CampaignRunner(result, _select(mf.design.campaigns, self.campaign, self.model)[0])


def _select(campaigns, name: Optional[str], path: str) -> list:
    if not campaigns:
        raise DesignError(f"{path}: the design declares no campaign (Design(campaigns=[es.Campaign(...)]))")
    if name is None:
        return list(campaigns)
    found = [c for c in campaigns if c.name == name]
    if not found:
        raise DesignError(f"{path}: no campaign {name!r} (the design has {', '.join(c.name for c in campaigns)})")
    return found


def campaign_folder(reports_dir: str, name: str) -> str:
    """``<reports_dir>/campaign_<name>``."""
    return os.path.join(reports_dir, f"campaign_{name}")


def _fingerprint(path: str, campaign, samples: int, chunk: int) -> str:
    import casadi

    from ..version import __version__

    with open(path, "rb") as fh:
        model = hashlib.sha256(fh.read()).hexdigest()
    text = json.dumps([model, campaign.to_dict(), samples, chunk, __version__, casadi.__version__], sort_keys=True,
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _command(path: str, name: str, samples: Optional[int]) -> str:
    return f"esiac-design {path} --campaign {name}" + (f" --samples {samples}" if samples is not None else "")


def run_campaigns(path: str, name: Optional[str] = None, samples: Optional[int] = None, out: Optional[str] = None,
                  reports: Optional[str] = None, engine: Optional[str] = None, workers: Optional[int] = None,
                  resume: bool = False, chunk_size: Optional[int] = None, progress: Optional[bool] = None,
                  sample: Optional[int] = None, on_chunk=None) -> List[CampaignOutcome]:
    """Run the campaigns of the model file ``path`` (all, or the one named ``name``) and write their reports.

    Parameters
    ----------
    samples : int, optional
        Overrides each campaign's sample count.
    out : str, optional
        The campaign's folder (default ``<reports>/campaign_<name>``; with several campaigns, the parent of
        their ``campaign_<name>`` folders).
    reports : str, optional
        Default ``reports/<model name>``.
    engine : str, optional
        None: local processes (``workers``, default every core); a ``dask.distributed`` scheduler address;
        ``"local"`` or ``"local:W"``: a Dask ``LocalCluster`` of W workers.
    resume : bool
        Continue the interrupted run in ``<folder>.partial/``.
    chunk_size : int, optional
        Samples per chunk (default: the campaign's, else about 32 chunks of at most 64).
    sample : int, optional
        Re-run this sample alone (``<folder>_sample_<K>/``).

    Raises
    ------
    DesignError
        No such campaign, a campaign that does not fit the design, a work folder in the way (or none to resume).
    esiac_sym.verify.campaigns.engines.CampaignInterrupted
        SIGINT: the finished chunks are kept for ``resume``.
    """
    mf = load_model_file(path)
    chosen = _select(mf.design.campaigns, name, path)
    base = reports or os.path.join("reports", mf.system.name)
    folders = {}
    for camp in chosen:  # before the design and minutes of work: the counts, the index, what the machine holds
        folders[camp.name] = (out if len(chosen) == 1 else campaign_folder(out, camp.name)) if out else \
            campaign_folder(base, camp.name)
        n = camp.sample_count(samples)
        if n < 1:
            raise DesignError(f"{path}: campaign {camp.name}: --samples must be at least 1")
        if sample is not None:
            if sample < 0 or sample >= n:
                more = f" (--samples {sample + 1} --sample {sample} runs it as part of a larger campaign)" \
                    if sample >= n else ""
                raise DesignError(f"{path}: campaign {camp.name} has {n} samples (0 to {n - 1}): --sample {sample} "
                                  f"is not one of them{more}")
            continue
        scenario = next((sc for sc in mf.design.scenarios if sc.name == camp.scenario), None)
        if scenario is not None:
            budget.check_budget(f"{path}: campaign {camp.name}", n, scenario.iterations, len(camp.vary),
                                folders[camp.name])
    result = design(mf.system, mf.design)
    outcomes = []
    for camp in chosen:
        folder, n = folders[camp.name], camp.sample_count(samples)
        if sample is not None:
            outcomes.append(_one_sample(path, result, camp, sample, folder))
            continue
        outcomes.append(_one_campaign(path, result, camp, n, samples, folder, engine, workers, resume,
                                      chunk_size, progress, on_chunk))
    return outcomes


def _one_sample(path, result, camp, index: int, folder: str) -> CampaignOutcome:
    runner = CampaignRunner(result, camp)
    t = time.perf_counter()
    run = runner.run(index, keep=True)
    target = f"{folder}_sample_{index}"
    spec = _spec(path, result, camp, runner, camp.sample_count(None), None)
    from ..report.campaign import sample_files

    files = sample_files(spec, run, result.system)
    record = json.loads(files.get("sample.json", "{}")) if "sample.json" in files else {}
    record.update({"model": result.name, "files": sorted(files)})
    files["sample.json"] = dumps_json(record)
    write_folder(target, files, model=result.name, marker="sample.json")
    rec = run.record
    return CampaignOutcome(camp.name, target, 1, int(rec["passed"]), {rec["failure"]: 1} if rec["failure"] else {},
                           (0.0, 1.0), time.perf_counter() - t, sample=index)


def _spec(path, result, camp, runner, n, samples_override) -> dict:
    spec = {"name": camp.name, "model": path, "model_name": result.name, "scenario": camp.scenario, "samples": n,
            "seed": camp.seed, "description": camp.description, "command": _command(path, camp.name, samples_override)}
    spec.update(runner.spec())
    diff = spec["plant_nominal_difference"]  # round-off (the same model) written as 0: the same bytes on any CPU
    spec["plant_nominal_difference"] = None if diff is None else (0.0 if diff < ROUNDOFF_FLOOR else round_sig(diff, 3))
    return spec


def _one_campaign(path, result, camp, n, samples_override, folder, engine, workers, resume, chunk_size, progress,
                  on_chunk) -> CampaignOutcome:
    t_start = time.perf_counter()
    kind, address, nworkers = engines.parse_engine(engine, workers)
    check_folder(folder, marker="report.json", model=result.name)  # before minutes of work
    work = folder.rstrip(os.sep) + ".partial"
    if os.path.exists(work) and not resume:
        raise DesignError(f"{work}: an interrupted run of campaign {camp.name} is there; add --resume to finish it, "
                          "or delete the folder to start again")
    if resume and not os.path.isdir(work):
        raise DesignError(f"{work}: nothing to resume (no interrupted run of campaign {camp.name})")
    cs = chunk_size or camp.chunk_size or max(1, min(MAX_CHUNK, -(-n // CHUNKS)))
    if resume:  # the chunking of the interrupted run
        with open(os.path.join(work, engines.SPEC), encoding="utf-8") as fh:
            cs = int(json.load(fh).get("chunk_size", cs)) if chunk_size is None else cs
    key = _fingerprint(path, camp, n, cs)
    runner = CampaignRunner(result, camp)
    factory = _Factory(os.path.abspath(path), camp.name, key)
    engines.runner_for(factory, built=runner)
    spec = _spec(path, result, camp, runner, n, samples_override)
    store = engines.CampaignStore(work, dict(spec, fingerprint=key, chunk_size=cs), resume)
    desc = {"local": f"local processes ({nworkers} workers)" if nworkers > 1 else "this process",
            "dask-local": f"Dask LocalCluster ({nworkers} workers)", "dask": f"Dask scheduler {address}"}[kind]
    _log.info("campaign %s: %d samples in chunks of %d on %s (%s)", camp.name, n, cs, desc, runner.how)
    records = engines.run_chunks(factory, store, engines.Chunking(n, cs), engine="local" if kind == "local" else kind,
                                 address=address, workers=nworkers, progress=progress, on_chunk=on_chunk)
    seconds = time.perf_counter() - t_start
    files = campaign_files(spec, records)
    report = json.loads(files["report.json"])
    files["run.json"] = dumps_json({"engine": desc, "workers": nworkers, "chunk_size": cs,
                                    "chunks": -(-n // cs), "wall_time_s": round(seconds, 2),
                                    "resumed": bool(resume), "how": runner.how})
    files[engines.RESULTS] = store.write_sorted  # streamed from the work folder, a chunk at a time
    report.update({"model": result.name, "files": sorted(files)})
    files["report.json"] = dumps_json(report)
    try:
        write_folder(folder, files, model=result.name, marker="report.json")
    except CodegenError as exc:  # a full disk, say: every sample is in the work folder, the old report intact
        raise CodegenError(f"{exc}; every sample is stored in {work}: run again with --resume to write the "
                           "report") from None
    shutil.rmtree(work, ignore_errors=True)
    st = report["statistics"]  # the report's own counts (its interval rounded to 6 digits)
    return CampaignOutcome(camp.name, folder, n, int(st["passed"]), dict(st["failures"]),
                           tuple(st["pass_rate_interval"]), seconds, engine=desc)
