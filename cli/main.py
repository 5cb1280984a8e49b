"""``esiac-design``: parse options, call :func:`esiac_sym.workflow.stages.run_model_file`, print.

Exit codes: 0 success; 1 model or design error (the model file, its system,
the linearization assumptions, the design choices, writing the output);
2 usage error (bad options, a model path missing or a directory);
3 verification failed (``--verify``: a scenario failed a criterion, faulted,
or the compiled C deviated from the symbolic loop); 4 stale (``--check``: the
output on disk differs from what this run makes, beyond rounding); 130
interrupted (``--campaign``: the finished chunks are kept, ``--resume`` goes on).
A campaign whose samples fail exits 0: its report gives the pass rate.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import os
import sys
import warnings

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_VERIFY_FAILED, EXIT_STALE, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130

_DESCRIPTION = """\
Design an extremum-seeking-based indirect adaptive controller (Benosman and Xia)
from a model file: derive the vector relative degree, b(xi) and A(xi) by Lie
derivatives and check the assumptions on the domain; choose Hurwitz gains and
solve At' P + P At = -I; build the nominal and robust ISS controllers and the
MES estimator; emit self-contained C for the controller, the MES, the cost
integrand and the reference; print a design summary and write everything,
with the JSON design record design.json and manifest.json, to OUT (default
generated/<model name>/), replacing it atomically.

With --verify, also simulate the scenarios the model file declares (closed
loop in CasADi integrators over the MES learning iterations, and again with
the compiled C in the loop) and write reports/<model name>/ (report.md,
report.json, figures).

The model file is Python and runs with your rights. It defines `system`
(an esiac_sym.System) and optionally `design` (an esiac_sym.Design)."""

_EPILOG = """\
exit codes: 0 success, 1 model or design error, 2 usage error, 3 verification
failed, 4 stale output (--check), 130 interrupted. Errors are one line on stderr:
'esiac-design: error: FILE[:LINE]: QUANTITY: REASON'."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="esiac-design", description=_DESCRIPTION, epilog=_EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", nargs="+", help="model file(s) (Python) defining `system` and optionally `design`")
    p.add_argument("--out", metavar="DIR", help="output folder (default: generated/<model name>; one model only)")
    p.add_argument("--real", choices=("double", "float"), default="double",
                   help="scalar type of the generated C code (default double)")
    p.add_argument("--no-codegen", action="store_true", help="write the design record only, no C code")
    p.add_argument("--no-write", action="store_true", help="design and print only; write nothing")
    p.add_argument("--force", action="store_true",
                   help="replace an output or report folder that holds another model's output (files esiac-design "
                        "did not write are never deleted)")
    p.add_argument("--verify", action="store_true",
                   help="simulate the model's scenarios and write the verification report")
    p.add_argument("--reports", metavar="DIR",
                   help="report folder for --verify (default: reports/<model name>; one model only)")
    p.add_argument("--no-sil", action="store_true",
                   help="--verify without the compiled C in the loop (neither the SIL nor the sampled runtime run)")
    p.add_argument("--fmu", action="store_true",
                   help="also write <out>.fmu: the runtime as an FMI 2.0 co-simulation FMU (C sources inside, a "
                        "binary for this machine)")
    p.add_argument("--pil", action="store_true",
                   help="run the runtime on QEMU's Cortex-M4F model (needs arm-none-eabi-gcc and qemu-system-arm) and "
                        "write reports/pil/<model name>/")
    p.add_argument("--iterations", type=int, metavar="N", help="--verify: override every scenario's iteration count")
    p.add_argument("--check", action="store_true",
                   help="write nothing; compare the output folder (and with --verify the report) with what this run "
                        "makes, rounding of the last kept digit apart; exit 4 when stale")
    p.add_argument("--tune-mes", action="store_true",
                   help="tune the MES on the first scenario (or --tune-scenario) from the model: identifiability, "
                        "the averaged estimator, a proposal and its closed-loop check; for a PhysicalParameters "
                        "design, a filtered ES over plants drawn from the parameters' prior instead (not at the "
                        "scenario's true values); recorded in design.json as a labelled alternative, run as "
                        "scenario <name>_tuned with --verify")
    p.add_argument("--tune-iterations", type=int, default=20, metavar="N",
                   help="--tune-mes: iterations within which the estimate error must fall below 10 %% of |Delta| "
                        "(default 20)")
    p.add_argument("--tune-target", type=float, metavar="F",
                   help="--tune-mes: the estimate error to reach, as a fraction of |Delta| (default 0.1; over the "
                        "prior of a PhysicalParameters design, the estimate's centre within 0.05 |theta|)")
    p.add_argument("--tune-form", choices=("esa", "esa_gen_discrete", "filtered_es", "newton_es"),
                   help="--tune-mes: the MES form to tune (default: the design's discrete form, else filtered_es)")
    p.add_argument("--tune-scenario", metavar="NAME", help="--tune-mes: the scenario to tune on (default: the first)")
    p.add_argument("--tune-mujoco", action="store_true",
                   help="--tune-mes over a prior: also run the proposal in MuJoCo on every plant drawn from the prior "
                        "(the scenario's MuJoCoPlant carrying each payload; about 12 s a plant for the Panda)")
    p.add_argument("--tune-runs", type=int, metavar="N",
                   help="--tune-mes: closed-loop runs the check may spend at most (default 192: the 8 best "
                        "predictions, 24 refinements, 160 searches; fewer take them in that order)")
    g = p.add_argument_group("robustness campaigns (Design(campaigns=[es.Campaign(...)]))")
    g.add_argument("--campaign", nargs="?", const="", metavar="NAME",
                   help="run the model file's campaign NAME (default: all) and write "
                        "reports/<model name>/campaign_<NAME>/; nothing else is written")
    g.add_argument("--samples", type=int, metavar="N", help="--campaign: override the declared sample count")
    g.add_argument("--campaign-out", metavar="DIR", help="--campaign: the campaign's output folder")
    g.add_argument("--dask", metavar="ADDRESS", help="--campaign: run on the dask.distributed scheduler ADDRESS, or "
                                                     "'local[:W]' for a LocalCluster of W workers")
    g.add_argument("--workers", type=int, metavar="N", help="--campaign: worker processes (default: every core)")
    g.add_argument("--chunk-size", type=int, metavar="N", help="--campaign: samples per chunk")
    g.add_argument("--resume", action="store_true", help="--campaign: finish an interrupted run (<folder>.partial/)")
    g.add_argument("--sample", type=int, metavar="K", help="--campaign: re-run sample K alone (its own report)")
    p.add_argument("--json", action="store_true", help="print the design record (JSON) instead of the summary")
    p.add_argument("--allow-internal-dynamics", action="store_true",
                   help="accept sum(r_i) < n (internal dynamics): reported, their stability not checked")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="model files processed side by side (default: one per core, at most one per file; 1: one "
                        "after the other); the output is printed in the order of the files either way")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    p.add_argument("--version", action="version", version=_version())
    return p


def _version() -> str:
    try:
        from importlib.metadata import version

        return f"esiac-design {version('esiac_sym')}"
    except Exception:  # noqa: BLE001
        return "esiac-design"


def _fail(msg: str, code: int) -> int:
    first = " ".join(str(msg).split())
    print(f"esiac-design: error: {first}", file=sys.stderr)
    return code


def _usage(parser: argparse.ArgumentParser, args) -> None:
    if len(args.model) > 1 and (args.out or args.reports):
        parser.error("--out and --reports take one model file")
    if args.iterations is not None and args.iterations < 1:
        parser.error("--iterations must be a positive integer")
    if args.jobs is not None and args.jobs < 1:
        parser.error("--jobs must be a positive integer")
    if args.tune_iterations < 1:
        parser.error("--tune-iterations must be a positive integer")
    if args.tune_target is not None and not 0 < args.tune_target < 1:
        parser.error("--tune-target must be a fraction of |Delta| in (0, 1)")
    if args.tune_runs is not None and args.tune_runs < 1:
        parser.error("--tune-runs must be a positive integer")
    if (args.tune_form or args.tune_scenario or args.tune_target is not None or args.tune_runs is not None
            or args.tune_mujoco) and not args.tune_mes:
        parser.error("--tune-form, --tune-target, --tune-scenario, --tune-runs and --tune-mujoco go with --tune-mes")
    if args.no_write and (args.verify or args.fmu or args.pil):
        parser.error("--verify, --fmu and --pil write files; they cannot be combined with --no-write")
    if args.check and (args.fmu or args.pil):
        parser.error("--check writes nothing; it cannot be combined with --fmu or --pil")
    if args.check and (args.no_write or args.force):
        parser.error("--check writes nothing; it cannot be combined with --no-write or --force")
    campaign_only = (args.samples, args.campaign_out, args.dask, args.workers, args.chunk_size, args.sample)
    if args.campaign is None and (any(v is not None for v in campaign_only) or args.resume):
        parser.error("--samples, --campaign-out, --dask, --workers, --chunk-size, --resume and --sample go with "
                     "--campaign")
    if args.campaign is not None:
        if len(args.model) > 1:
            parser.error("--campaign takes one model file")
        if args.verify or args.check or args.tune_mes or args.fmu or args.pil or args.json or args.out:
            parser.error("--campaign runs alone: not with --verify, --check, --tune-mes, --fmu, --pil, --json, --out")
        for flag, v in (("--samples", args.samples), ("--workers", args.workers), ("--chunk-size", args.chunk_size)):
            if v is not None and v < 1:
                parser.error(f"{flag} must be a positive integer")
        if args.sample is not None and args.sample < 0:
            parser.error("--sample must be a sample index >= 0")
        if args.sample is not None and (args.resume or args.dask):
            parser.error("--sample runs one sample here; not with --resume or --dask")
    for path in args.model:
        if not os.path.exists(path):
            raise SystemExit(_fail(f"{path}: model file does not exist", EXIT_USAGE))
        if os.path.isdir(path):
            raise SystemExit(_fail(f"{path}: is a directory, not a model file", EXIT_USAGE))


class _CasadiToLog:
    """``sys.stderr`` while a model runs: CasADi's ``WARNING(...)`` messages go to the log, the rest passes.

    CasADi writes a warning in pieces (``"CasADi - "``, the date, ``' WARNING("'``,
    the text, ``'") ['``, the source, ``"]\n"``); they are gathered up to the
    closing ``]`` and logged at INFO (``-v`` shows them), so that an error stays
    one line and a success prints nothing on stderr.
    """

    def __init__(self, stream, log: logging.Logger):
        self._stream, self._log, self._buf, self._bol = stream, log, None, True

    def write(self, text: str) -> int:
        if self._buf is None and self._bol and text.startswith("CasADi - "):
            self._buf = ""
        if self._buf is not None:
            self._buf += text
            if self._buf.endswith("]\n"):
                self._log.info("%s", self._buf.strip())
                self._buf = None
            return len(text)
        self._bol = text.endswith("\n")
        return self._stream.write(text)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:  # tqdm asks
        return self._stream.isatty()

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def _captured():
    """Python warnings (SciPy's RuntimeWarning, a model's own) and CasADi warnings into the ``-v`` log."""
    log = logging.getLogger("esiac_sym.warnings")
    old = sys.stderr
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sys.stderr = _CasadiToLog(old, log)
        try:
            yield
        finally:
            sys.stderr = old
            for w in caught:
                log.info("%s:%s: %s: %s", w.filename, w.lineno, w.category.__name__, w.message)


def _guarded(path: str, args, call, interrupted: str):
    """``(call(), None)``, or ``(None, exit code)`` after printing the one-line error of what it raised."""
    from esiac_sym import EsiacError
    from esiac_sym.verify.campaigns.engines import CampaignInterrupted

    try:
        with _captured():
            return call(), None
    except (KeyboardInterrupt, CampaignInterrupted) as exc:
        if args.debug:
            raise
        return None, _fail(f"{path}: {exc if isinstance(exc, CampaignInterrupted) else interrupted}", EXIT_INTERRUPTED)
    except EsiacError as exc:
        if args.debug:
            raise
        msg = str(exc)
        return None, _fail(msg if msg.startswith(path) else f"{path}: {msg}", EXIT_ERROR)
    except Exception as exc:  # noqa: BLE001 - an unexpected failure still gets one line
        if args.debug:
            raise
        return None, _fail(f"{path}: internal error {type(exc).__name__}: {exc} (rerun with --debug)", EXIT_ERROR)


def _run_campaign(path: str, args) -> int:
    from esiac_sym.workflow.campaigns import run_campaigns

    outcomes, code = _guarded(path, args, lambda: run_campaigns(
        path, name=args.campaign or None, samples=args.samples, out=args.campaign_out, reports=args.reports,
        engine=args.dask, workers=args.workers, resume=args.resume, chunk_size=args.chunk_size, sample=args.sample),
        "interrupted; the finished chunks are kept: rerun with --resume")
    if code is not None:
        return code
    for o in outcomes:
        shown = os.path.relpath(o.folder)
        print(o.line())
        print(f"report: {os.path.join(o.folder if shown.startswith('..') else shown, 'report.md')}")
        if o.engine:
            print(f"... {o.samples} samples in {o.seconds:.1f} s on {o.engine}")
    return EXIT_OK


def _run_one(path: str, args) -> int:
    from esiac_sym.artifacts import dumps_json
    from esiac_sym.report.tables import claims_table, summary_table
    from esiac_sym.workflow.stages import run_model_file

    run, code = _guarded(path, args, lambda: run_model_file(
        path, out=args.out, write=not args.no_write, allow_internal_dynamics=args.allow_internal_dynamics,
        force=args.force, real=args.real, codegen=not args.no_codegen, verify=args.verify, reports=args.reports,
        sil=not args.no_sil, iterations=args.iterations, check=args.check, tune=args.tune_mes,
        tune_iterations=args.tune_iterations, tune_form=args.tune_form, tune_scenario=args.tune_scenario,
        tune_target=args.tune_target, tune_runs=args.tune_runs, tune_mujoco=args.tune_mujoco, fmu=args.fmu,
        pil=args.pil),
        "interrupted; every output folder is whole (the previous or the new one)")
    if code is not None:
        return code
    if args.json:
        sys.stdout.write(dumps_json(run.result.to_dict()))
    else:
        print(run.result.summary())
        if run.tuning is not None:
            if getattr(run.tuning, "original", None) is not None:
                print(f"estimator analysis (scenario {run.tuning.scenario}, the design's law):")
                for f in run.tuning.original.findings:
                    print(f"  {f}")
            if getattr(run.tuning, "analysis", None) is not None:  # a tuning over the prior has no one scenario's
                print(f"estimator analysis (scenario {run.tuning.scenario}, as tuned):")
                for f in run.tuning.analysis.findings:
                    print(f"  {f}")
            print("\n".join(run.tuning.lines()))
        if run.output_dir:
            what = "design record" if args.no_codegen else "design record, C code and build files"
            shown = os.path.relpath(run.output_dir)
            print(f"wrote {run.output_dir if shown.startswith('..') else shown}/ ({what})")
        if run.fmu:
            print(f"wrote {os.path.relpath(run.fmu)} (FMI 2.0 co-simulation FMU of the runtime)")
        if run.pil:
            print(f"wrote {os.path.relpath(run.pil)}/ (the runtime on the Cortex-M4F model)")
    vr = run.verification
    if run.differences is not None:
        if vr is not None:
            print(summary_table(vr), file=sys.stderr if args.json else sys.stdout)
        for folder, diffs in run.differences.items():
            shown = os.path.relpath(folder)
            shown = folder if shown.startswith("..") else shown
            if not diffs:
                print(f"current: {shown}/")
            for d in diffs:
                print(f"stale: {shown}/{d}")
        if not run.current:
            print(f"esiac-design: {path}: output is stale; rerun without --check to regenerate", file=sys.stderr)
            return EXIT_STALE
        return EXIT_OK if vr is None or vr.passed else EXIT_VERIFY_FAILED
    if vr is not None:
        stream = sys.stderr if args.json else sys.stdout
        print(summary_table(vr), file=stream)
        for rep in vr.scenarios:
            if rep.analysis is not None and rep.analysis.findings:
                print(f"estimator analysis (scenario {rep.name}; every scenario's in the report):", file=stream)
                for f in rep.analysis.findings:
                    print(f"  {f}", file=stream)
                break
        claims = claims_table(vr)
        if claims:
            print(claims, file=stream)
        print(f"report: {os.path.join(vr.out_dir, 'report.md')}", file=stream)
        if not vr.passed:
            print(f"esiac-design: {path}: verification FAILED (see {vr.out_dir}/report.md)", file=sys.stderr)
            return EXIT_VERIFY_FAILED
    return EXIT_OK


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="esiac-design: %(message)s", stream=sys.stderr)
    try:
        _usage(parser, args)
    except SystemExit as exc:
        return int(exc.code)
    jobs = _jobs(args) if args.campaign is None else 1
    if jobs > 1:
        return _run_parallel(args, jobs)
    if args.campaign is not None:
        return _run_campaign(args.model[0], args)
    worst = EXIT_OK
    for i, path in enumerate(args.model):
        if i:
            print()
        code = _run_one(path, args)
        if code == EXIT_INTERRUPTED:
            return code
        worst = max(worst, code) if code != EXIT_OK else worst
    return worst


def _jobs(args) -> int:
    """How many model files run at once: ``--jobs``, else one per core (at most one per file); 1 without fork."""
    import multiprocessing

    from esiac_sym.artifacts import available_cores

    n = len(args.model)
    if n < 2 or args.debug or "fork" not in multiprocessing.get_all_start_methods():
        return 1
    return max(1, min(n, args.jobs if args.jobs is not None else available_cores()))


def _child(path: str, args, conn) -> None:
    """One model file in a forked process: its exit code and everything it printed, sent back whole."""
    out, err = io.StringIO(), io.StringIO()
    sys.stdout, sys.stderr = out, err
    for h in logging.getLogger().handlers:  # -v log lines go with the file's other output
        if isinstance(h, logging.StreamHandler):
            h.setStream(err)
    try:
        code = _run_one(path, args)
    except BaseException as exc:  # noqa: BLE001 - reported by the parent
        code = _fail(f"{path}: internal error {type(exc).__name__}: {exc} (rerun with --debug)", EXIT_ERROR)
    sys.stdout.flush()
    conn.send((code, out.getvalue(), err.getvalue()))
    conn.close()


def _run_parallel(args, jobs: int) -> int:
    """The model files side by side in forked processes (``jobs`` at a time), printed in their order.

    Each file's outputs are its own folders, written atomically as in a sequential run; the exit code is the
    worst of the files' (130 when any was interrupted).
    """
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    sys.stdout.flush()
    sys.stderr.flush()
    results: dict = {}
    running: list = []
    pending = list(enumerate(args.model))
    try:
        while pending or running:
            while pending and len(running) < jobs:
                i, path = pending.pop(0)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(path, args, send))
                proc.start()
                send.close()
                running.append((i, path, proc, recv))
            i, path, proc, recv = running.pop(0)
            try:
                results[i] = recv.recv()
            except EOFError:  # the child died without reporting (killed)
                results[i] = (EXIT_ERROR, "", f"esiac-design: error: {path}: the worker process ended "
                                              f"(exit {proc.exitcode}) without a result\n")
            proc.join()
    except KeyboardInterrupt:
        for _, _, proc, _ in running:
            proc.join(30)
        print("esiac-design: error: interrupted; every output folder is whole (the previous or the new one)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    worst = EXIT_OK
    for i in range(len(args.model)):
        code, out, err = results[i]
        if i:
            print()
        sys.stdout.write(out)
        sys.stdout.flush()
        sys.stderr.write(err)
        sys.stderr.flush()
        if code == EXIT_INTERRUPTED:
            worst = EXIT_INTERRUPTED
        elif worst != EXIT_INTERRUPTED and code != EXIT_OK:
            worst = max(worst, code)
    return worst


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
