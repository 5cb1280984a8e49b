"""The pipeline's stages run in order: model file -> design -> codegen -> verify -> report.

The only module that knows every stage: :func:`run_model_file` is the one call
of the command line, :func:`verify_design` verifies a design and writes its
report. Each stage alone knows only the stages before it (see the stage
folders' ``__init__`` docstrings).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from dataclasses import dataclass
import tempfile
from typing import Any, Dict, List, Optional, Sequence

from ..artifacts import check_folder, compare_files, dumps_json, read_folder, write_folder
from ..numbers import round_sig
from ..modelfile import load_model_file
from ..report.write import NESTED, check_report_folder, write_report
from ..synthesis.pipeline import Design, DesignResult, design
from ..verify.verification import VerificationResult, check_scenarios, verify_scenarios

__all__ = ["RunResult", "run_model_file", "verify_design", "output_files", "write_output", "default_output_dir"]

_log = logging.getLogger(__name__)


def verify_design(result: DesignResult, out_dir: Optional[str] = None, sil=None,
                  scenarios: Optional[Sequence[Any]] = None, progress: Optional[bool] = None, write: bool = True,
                  iterations: Optional[int] = None, probes: bool = True, force: bool = False,
                  analysis: bool = True, mujoco: bool = True) -> VerificationResult:
    """Verify ``result`` on its scenarios and write the report.

    The verification stage (:func:`esiac_sym.verify.verification.verify_scenarios`)
    returns data; the report stage (:func:`esiac_sym.report.write.write_report`)
    renders and writes it.

    Parameters
    ----------
    result : DesignResult
        The design (:func:`esiac_sym.design`), with its scenarios in ``result.spec``.
    out_dir : str, optional
        Report folder, default ``reports/<model name>`` (replaced atomically).
        Not used with ``write=False``.
    sil : None, "auto", True or str
        Software in the loop with the compiled C controller and MES, on the
        scenarios that ask for it (``Scenario.sil``; default the first
        scenario): None/False skips it everywhere; "auto" runs it when a C
        compiler is found and the code builds; True requires it; a str is a
        generated folder (``generated/<name>``) to build instead of generating
        afresh (a scenario with a design ``variant`` generates its own).
    scenarios : sequence of Scenario, optional
        Default ``result.spec.scenarios``.
    progress : bool, optional
        tqdm bar over the iterations; default only when stderr is a TTY.
    write : bool
        Write ``report.md``, ``report.json``, ``timing.json`` and the figures.
    iterations : int, optional
        Override every scenario's iteration count (short runs).
    probes : bool
        Run the cost-landscape and integration-accuracy probes.
    force : bool
        Replace a report folder that holds another model's report (never
        files the tool did not write).
    analysis : bool
        Analyse the estimator of every scenario that has one
        (:func:`esiac_sym.tuning.identifiability.analyse_estimator`: Hessian,
        identifiability, the cost assumption, the averaged prediction); the
        local minimization runs for scenarios of kind ``nominal``, ``faithful``
        and ``improvement``.
    mujoco : bool
        Run the MuJoCo runs of the scenarios whose plant is an
        :class:`~esiac_sym.verify.plants.mujoco.MuJoCoPlant` (with their sampled
        runs; a C compiler and the mujoco package needed), compared per
        iteration with the sampled run; False: those scenarios run as the
        others (the command line's ``--no-sil``).

    Returns
    -------
    VerificationResult
        ``.passed`` is False when a scenario failed a criterion, faulted, or
        its SIL deviated (or its MuJoCo run stopped); ``.out_dir`` is the report
        folder when written. A scenario with a plant of its own has
        ``.scenarios[i].plant`` (:class:`~esiac_sym.verify.plants.model_plant.PlantInfo`) and,
        for a MuJoCo plant, ``.scenarios[i].mujoco``
        (:class:`~esiac_sym.verify.targets.mujoco.MuJoCoComparison`: ``J_casadi``,
        ``J_mujoco``, ``J_relative_difference``, ``agrees``, ``causes``, ...).

    Raises
    ------
    DesignError
        No scenarios, or a scenario that does not fit the design (checked
        for all of them before any is simulated).
    CodegenError
        The report folder may not be replaced (checked before verifying) or
        writing it fails.

    Examples
    --------
    README's pendulum, 3 iterations, no C in the loop, the report written to a
    temporary folder (``report.md``, ``report.json``, ``timing.json``, the figures):

    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> import os, shutil, tempfile
    >>> folder = tempfile.mkdtemp()
    >>> vr = es.verify_design(res, out_dir=os.path.join(folder, "pendulum"), sil=None, iterations=3,
    ...                       probes=False)
    >>> vr.passed, os.path.basename(vr.out_dir)
    (True, 'pendulum')
    >>> sorted(f for f in os.listdir(vr.out_dir) if not f.endswith(".png"))
    ['report.json', 'report.md', 'timing.json']
    >>> shutil.rmtree(folder)

    With ``write=False`` nothing is written and ``out_dir`` is not needed:

    >>> es.verify_design(res, sil=None, write=False, iterations=3, analysis=False).out_dir is None
    True
    """
    out_dir = out_dir or os.path.join("reports", result.name)
    if write:
        check_report_folder(out_dir, result.name, force=force)
    vr = verify_scenarios(result, sil=sil, scenarios=scenarios, progress=progress, iterations=iterations,
                          probes=probes, mujoco=mujoco)
    if analysis:
        vr = _with_analyses(vr)
    if write:
        vr = dataclasses.replace(vr, out_dir=write_report(vr, out_dir, force=force))
    return vr


def _with_analyses(vr: VerificationResult) -> VerificationResult:
    """Each scenario report with its estimator analysis (:mod:`esiac_sym.tuning`), when it has an MES."""
    from ..errors import EsiacError
    from ..tuning.identifiability import analyse_estimator

    reps = []
    for rep in vr.scenarios:
        an = None
        if rep.design.mes is not None and rep.design.controller.n_params and rep.simulation.iterations:
            try:
                an = analyse_estimator(rep.design, rep.scenario, minimize=rep.scenario.kind != "sensitivity",
                                       iterations=rep.simulation.iterations)
            except EsiacError as exc:
                _log.warning("scenario %s: estimator analysis failed: %s", rep.name, exc)
        reps.append(dataclasses.replace(rep, analysis=an))
    return dataclasses.replace(vr, scenarios=tuple(reps))


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_model_file` did (``verification`` is None unless asked for)."""

    result: DesignResult
    output_dir: Optional[str]
    verification: Any = None
    #: with ``tune``: the MES tuning (:class:`esiac_sym.tuning.tune.MESTuning`)
    tuning: Any = None
    #: with ``check``: what differs from the folders on disk (empty: current), per folder
    differences: Optional[Dict[str, List[str]]] = None
    #: with ``fmu``: the FMU written; with ``pil``: the processor-in-the-loop report folder
    fmu: Optional[str] = None
    pil: Optional[str] = None

    @property
    def current(self) -> bool:
        """With ``check``: nothing but rounding differs from the folders on disk."""
        return not any(self.differences.values()) if self.differences is not None else True


def default_output_dir(name: str) -> str:
    """``generated/<name>`` under the current working directory."""
    return os.path.join("generated", name)


def output_files(result: DesignResult, model_file: str, real: str = "double", codegen: bool = True,
                 tuning: Any = None) -> dict:
    """Every file of the output folder, name -> text: ``design.json`` and, with ``codegen``, the C code.

    ``design.json`` is the design record with ``model_file``, ``files``, the
    sorted names of every file of the folder (``design.json`` included), and
    ``build_products``, what the generated Makefile builds in the folder (the
    files its ``make clean`` deletes): :func:`esiac_sym.artifacts.write_folder`
    replaces a folder only when it holds nothing else.
    """
    files = {}
    if codegen:
        from ..codegen.generate import generate

        files = generate(result, real)
        _log.info("generated %d files of C code and build support (%s)", len(files), real)
    record = result.to_dict()
    record["model_file"] = model_file
    if tuning is not None:
        record["mes_tuning"] = tuning.to_dict()
    record["files"] = sorted(set(files) | {"design.json"})
    record["build_products"] = _build_products(files.get("Makefile", ""))
    files["design.json"] = dumps_json(record)
    return files


def _build_products(makefile: str) -> List[str]:
    """The files the generated Makefile builds in its folder: those its ``clean`` rule deletes (none without one)."""
    m = re.search(r"^clean:\n\trm -f ([^\n$;&|]*)$", makefile, re.M)
    return sorted(m.group(1).split()) if m else []


def _legacy_output(record: dict) -> List[str]:
    """What esiac_sym wrote into ``generated/<name>/`` before its design.json listed the folder's files."""
    name = str(record.get("model", ""))
    return ["design.json", "manifest.json", "README.md", "Makefile", "CMakeLists.txt", f"{name}.c", f"{name}.h",
            f"example_{name}.c", f"{name}.o", f"lib{name}.a", f"example_{name}"]  # with what its Makefile built


def write_output(target: str, files: Dict[str, str], model: str, force: bool = False) -> str:
    """Write the output folder (:func:`output_files`) to ``target`` atomically; returns the absolute path.

    Replaced only when it holds nothing but files esiac_sym wrote there and
    what its Makefile built (the lists in its ``design.json``; for a folder
    of an earlier version, whose record lists no files: the files written
    now and the design record, C source, header, example, manifest, README,
    build files and make's object, library and example of the model it
    names), and another model's output only with ``force``
    (:func:`esiac_sym.artifacts.write_folder`).
    """
    return write_folder(target, files, model=model, force=force, legacy=_legacy_output)


def run_model_file(path: str, out: Optional[str] = None, write: bool = True,
                   allow_internal_dynamics: Optional[bool] = None, force: bool = False,
                   real: str = "double", codegen: bool = True, verify: bool = False,
                   reports: Optional[str] = None, sil: bool = True, iterations: Optional[int] = None,
                   progress: Optional[bool] = None, check: bool = False, tune: bool = False,
                   tune_iterations: int = 20, tune_form: Optional[str] = None,
                   tune_scenario: Optional[str] = None, tune_target: Optional[float] = None,
                   tune_runs: Optional[int] = None, tune_mujoco: bool = False, fmu: bool = False,
                   pil: bool = False) -> RunResult:
    """Load ``path``, design, generate the C code and write the folder ``out``.

    ``out`` defaults to ``generated/<name>``; it receives ``design.json`` (the
    design record) and, with ``codegen``, the C sources, header, build files,
    example, ``manifest.json`` and ``README.md`` (:func:`esiac_sym.codegen.generate.generate`,
    in ``real`` precision). The folder is replaced atomically; on any error
    nothing is written. A folder that holds files esiac_sym did not write is
    never replaced; one with another model's output only with ``force``
    (:func:`write_output`).

    Everything is checked before anything is written: with ``verify``, every
    scenario against the design (:func:`esiac_sym.verify.verification.check_scenarios`)
    and the report folder, then the output folder.

    With ``verify``, the design's scenarios are simulated and reported into
    ``reports`` (default ``reports/<name>``) by :func:`esiac_sym.verify_design`,
    with the compiled C in the loop when ``sil`` (built from the folder just
    written when there is one; also the MuJoCo runs of MuJoCo plants);
    ``iterations`` overrides every scenario's count.

    With ``check``, nothing is written: the files are made as usual (the report
    in a temporary folder) and compared with ``out`` (and ``reports``) by
    :func:`esiac_sym.artifacts.compare_files`, which tells a real change from
    a last-digit rounding flip; ``differences`` lists what is stale.

    With ``tune``, the MES is tuned on the first scenario (or ``tune_scenario``)
    by :func:`esiac_sym.tuning.tune.tune_mes` (``tune_iterations``,
    ``tune_form``, ``tune_target``; ``tune_runs`` closed-loop runs at most; for a PhysicalParameters design
    :func:`esiac_sym.tuning.prior.tune_over_prior`, with ``tune_mujoco`` its MuJoCo check); ``design.json``
    records the proposal under ``mes_tuning`` as a labelled alternative (the design itself is unchanged) and, with
    ``verify``, a scenario ``<name>_tuned`` (kind ``improvement``) runs it.

    With ``fmu``, the runtime is also packaged as an FMI 2.0 co-simulation FMU,
    ``<out>.fmu`` beside the output folder (:func:`esiac_sym.codegen.fmu.design_fmu`;
    its binary is for this machine). With ``pil``, the runtime runs on the
    Cortex-M4F model in QEMU (:func:`run_pil`) and ``reports/pil/<name>/`` gets
    its report.
    """
    if pil:  # checked before anything is written
        from ..errors import CodegenError
        from ..verify.targets.pil.measure import pil_available

        if not pil_available():
            raise CodegenError("--pil needs arm-none-eabi-gcc, arm-none-eabi binutils and qemu-system-arm on PATH "
                               "(Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    mf = load_model_file(path)
    spec = mf.design
    if allow_internal_dynamics:
        spec = dataclasses.replace(spec or Design(), allow_internal_dynamics=True)
    result = design(mf.system, spec)
    if verify or tune:  # scenarios and their MuJoCo plants, before anything is written
        check_scenarios(result, mujoco=bool(verify and sil))
    tuning = _tune(result, tune_scenario, tune_iterations, tune_form, tune_target, tune_runs, tune_mujoco) \
        if tune else None
    extra = _tuned_scenarios(result, tuning) if (tuning is not None and verify) else None
    target = None
    report_dir = reports or os.path.join("reports", mf.system.name)
    if check:
        run = _check(result, os.path.basename(path), out or default_output_dir(mf.system.name), report_dir,
                     real=real, codegen=codegen, verify=verify, sil=sil, iterations=iterations, progress=progress,
                     tuning=tuning, scenarios=extra)
        return dataclasses.replace(run, tuning=tuning)
    if write:
        files = output_files(result, os.path.basename(path), real=real, codegen=codegen, tuning=tuning)
        target = out or default_output_dir(mf.system.name)
        if verify:  # both folders, before either is written
            check_folder(target, sorted(files), model=mf.system.name, force=force, legacy=_legacy_output)
            check_report_folder(report_dir, mf.system.name, force=force)
        target = write_output(target, files, model=mf.system.name, force=force)
        _log.info("wrote %s", target)
    verification = None
    if verify:
        sil_arg = (target if (target and codegen and real == "double") else "auto") if sil else None
        verification = verify_design(result, out_dir=report_dir, sil=sil_arg, iterations=iterations,
                                     progress=progress, force=force, scenarios=extra, mujoco=sil)
    fmu_path = pil_dir = None
    if fmu:
        from ..codegen.fmu import design_fmu

        where = target or default_output_dir(mf.system.name)
        fmu_path = str(design_fmu(result, os.path.normpath(where) + ".fmu", real))
        _log.info("wrote %s", fmu_path)
    if pil:
        pil_dir = run_pil(result, os.path.join(os.path.dirname(os.path.normpath(report_dir)) or ".", "pil",
                                               mf.system.name), force=force)
    return RunResult(result=result, output_dir=target, verification=verification, tuning=tuning, fmu=fmu_path,
                     pil=pil_dir)


def run_pil(result: DesignResult, folder: str, force: bool = False) -> str:
    """The runtime on the Cortex-M4F model: report ``folder/report.md`` and ``report.json``; the folder.

    The inputs are the states of a host sampled run of the design's first scenario that has one (a cycle and
    40 samples of the next, so one MES update runs); float and double builds.
    """
    from ..errors import DesignError
    from ..report.pil import pil_markdown
    from ..verify.targets.pil.measure import pil_report
    from ..verify.targets.replay import recorded_ops

    scen = [s for s in result.spec.scenarios if s.sample_period is not False and not s.variant]
    if not scen:
        raise DesignError("--pil: no scenario of the design's own law runs sampled (sample_period False everywhere)")
    des, ops, T_s = recorded_ops(result, scen[0])
    rep = pil_report(des, ops)
    rep = dict(round_sig(rep, 6), model=result.system.name, scenario=scen[0].name, T_s=T_s,
               files=["report.json", "report.md"])
    files = {"report.json": dumps_json(rep), "report.md": pil_markdown(rep)}
    return write_folder(folder, files, model=result.system.name, force=force, marker="report.json")


def _tune(result: DesignResult, name: Optional[str], iterations: int, form: Optional[str],
          target: Optional[float] = None, runs: Optional[int] = None, mujoco: bool = False):
    from ..errors import DesignError
    from ..tuning.prior import tune_over_prior
    from ..tuning.tune import tune_mes

    scen = list(result.spec.scenarios)
    if name is not None:
        found = [s for s in scen if s.name == name]
        if not found:
            raise DesignError(f"--tune-mes: no scenario {name!r} (the model declares {[s.name for s in scen]})")
        sc = found[0]
    else:
        sc = scen[0]
    if result.controller.case == "parameters" and form in (None, "filtered_es"):  # over the prior, not at Delta
        _log.info("tuning the MES over the prior of %s", ", ".join(result.system.parameters.names))
        extra = {} if runs is None else {"runs": runs}
        return tune_over_prior(result, sc, iterations=iterations, **({} if target is None else {"target": target}),
                               mujoco=mujoco, **extra)
    if mujoco:
        raise DesignError("--tune-mujoco checks a tuning over the prior in MuJoCo: it needs a PhysicalParameters "
                          "design (and --tune-form filtered_es or none)")
    if target is None:
        target = 0.1
    _log.info("tuning the MES on scenario %s", sc.name)
    budget = {}
    if runs is not None:  # the predictions first, then the refinements, then the search
        attempts = min(8, runs)
        refine = min(24, runs - attempts)
        budget = {"attempts": attempts, "refine": refine, "search": runs - attempts - refine}
    return tune_mes(result, sc, iterations=iterations, form=form, target=target, **budget)


def _tuned_scenarios(result: DesignResult, tuning) -> Optional[list]:
    """The design's scenarios and one that runs the tuned MES (kind ``improvement``)."""
    scen = list(result.spec.scenarios)
    if not tuning.feasible:
        return None
    base = next(s for s in scen if s.name == tuning.scenario)
    variant = dict(base.variant or {}, **tuning.variant())
    delta_norm = tuning.delta_norm
    tuned = dataclasses.replace(base, name=f"{base.name}_tuned", kind="improvement", variant=variant, claims=(),
                                sil=False, iterations=2 * tuning.iterations,
                                criteria=tuning.criteria(delta_norm),
                                description=f"The MES tuned by --tune-mes on scenario {base.name} "
                                f"({tuning.form}; not the paper's numbers): {tuning.spec_text()}"
                                + (f"; {tuning.law_note}" if tuning.law_note else "")
                                + f". Criteria: what the tuning promised (the estimate error within "
                                f"{tuning.target:g} |Delta| from iteration {tuning.iterations} on, J ten times lower), "
                                "not the base scenario's")
    return scen + [tuned]


#: Files of a report folder that differ on every run (wall-clock times): never compared.
VOLATILE = ("timing.json",)


def _check(result: DesignResult, model_file: str, target: str, report_dir: str, real: str, codegen: bool,
           verify: bool, sil: bool, iterations: Optional[int], progress: Optional[bool], tuning: Any = None,
           scenarios: Optional[list] = None) -> RunResult:
    """``run_model_file(check=True)``: compare instead of writing."""
    files = output_files(result, model_file, real=real, codegen=codegen, tuning=tuning)
    diffs = {target: compare_files(files, target)}
    verification = None
    if verify:
        with tempfile.TemporaryDirectory(prefix="esiac_check_") as tmp:
            gen = write_output(os.path.join(tmp, "generated"), files, model=result.name)
            sil_arg = (gen if codegen and real == "double" else "auto") if sil else None
            verification = verify_design(result, out_dir=os.path.join(tmp, "report"), sil=sil_arg,
                                         iterations=iterations, progress=progress, scenarios=scenarios, mujoco=sil)
            diffs[report_dir] = compare_files(read_folder(verification.out_dir, VOLATILE), report_dir, VOLATILE,
                                              keep=NESTED)
        verification = dataclasses.replace(verification, out_dir=None)
    return RunResult(result=result, output_dir=None, verification=verification, differences=diffs)
