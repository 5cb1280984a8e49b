"""Child process of the pipeline and scaling sections: one design in a fresh interpreter, timed by stage.

Run as a script (``python benchmarks/_driver.py MODE ...``) so that nothing is
imported before the clock starts; prints one JSON object on its last line.

``pipeline MODEL OUT``
    ``esiac-design MODEL --out OUT --force`` in this process (the CLI's own
    ``main``), with the design's stages wrapped in timers.
``scaling N OUT [SYM_OUT]``
    The planar n-link arm of ``esiac_sym.library`` with a Case 1 design, its C
    generated and written to ``OUT``; with ``SYM_OUT``, also the same arm as a
    plain ``System`` (no mechanical form: ``H^-1`` symbolic), written there.
``imports MODULE``
    Seconds to import ``MODULE`` after ``esiac_sym``.
"""

import json
import os
import sys
import time

__all__ = ["main", "pipeline", "scaling", "imports"]

T_START = time.time()
PC_START = time.perf_counter()
sys.path.pop(0)  # this folder: its modules must not shadow anything


_HEAVY = ("control", "matplotlib", "matplotlib.pyplot", "scipy.signal", "scipy.optimize", "scipy.integrate", "tqdm")


def imports() -> dict:
    """Seconds to import each heavy module after ``esiac_sym`` (each in its own fresh process: call per module)."""
    import importlib

    t = time.perf_counter()
    import esiac_sym  # noqa: F401

    base = time.perf_counter() - t
    mod = sys.argv[2]
    t = time.perf_counter()
    importlib.import_module(mod)
    return {"esiac_sym": base, "module": mod, "seconds": time.perf_counter() - t}


def _timed(module, attr, stages, key):
    """Replace ``module.attr`` by a wrapper adding its wall time to ``stages[key]``."""
    fn = getattr(module, attr, None)
    if fn is None:  # the core was reorganized: that stage is then counted in "other"
        return

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            stages[key] = stages.get(key, 0.0) + time.perf_counter() - t

    setattr(module, attr, wrapper)


def _peak():
    """Peak RSS of this process's image in KiB: VmHWM (reset by exec), else getrusage's ru_maxrss, which on Linux
    also counts the parent's memory copied at fork before the exec (a large parent inflates it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def pipeline(model: str, out: str) -> dict:
    stages = {}
    t = time.perf_counter()
    import esiac_sym.workflow.stages
    from esiac_cli import main as cli

    stages["imports"] = time.perf_counter() - t
    import importlib

    # the stage modules whose names the pipeline calls: patched there to time each step
    codegen, design, runner = (importlib.import_module(f"esiac_sym.{m}")
                               for m in ("codegen.generate", "synthesis.pipeline", "workflow.stages"))
    _timed(runner, "load_model_file", stages, "model file")
    _timed(design, "linearize", stages, "linearization")
    _timed(design, "design_gains", stages, "gains + Lyapunov")
    _timed(design, "lyapunov_certificate", stages, "gains + Lyapunov")
    for attr in ("build_reference", "build_controller", "build_mes", "build_cost"):
        _timed(design, attr, stages, "controller, MES, cost")
    _timed(codegen, "generate", stages, "code generation")
    _timed(runner, "write_folder", stages, "write files")
    t = time.perf_counter()
    with open(os.devnull, "w") as null:
        stdout, sys.stdout = sys.stdout, null
        try:
            code = cli.main([model, "--out", out, "--force"])
        finally:
            sys.stdout = stdout
    stages["cli total"] = time.perf_counter() - t
    if code != 0:
        raise SystemExit(f"esiac-design exited {code}")
    heavy = [m for m in _HEAVY if m in sys.modules]
    return {"stages": stages, "maxrss_kib": _peak(), "heavy_modules": heavy}


def scaling(n: int, out: str, sym_dir: str = "") -> dict:
    stages = {}
    t = time.perf_counter()
    import casadi as ca

    import esiac_sym as es
    from esiac_sym.codegen import generate as codegen, trig
    from esiac_sym.artifacts import write_folder

    stages["imports"] = time.perf_counter() - t
    t = time.perf_counter()
    arm = es.library.planar_manipulator(n, name=f"arm{n}")
    stages["model"] = time.perf_counter() - t
    t = time.perf_counter()
    lin = es.linearize(arm.system)
    stages["linearization"] = time.perf_counter() - t
    spec = es.Design(gains=es.ExplicitGains([[1.0, 1.0]] * n), uncertainty=es.Case1())
    t = time.perf_counter()
    res = es.design(arm.system, spec)
    stages["design (incl. its linearization)"] = time.perf_counter() - t
    t = time.perf_counter()
    files = codegen.generate(res)
    stages["code generation"] = time.perf_counter() - t
    t = time.perf_counter()
    write_folder(out, files, force=True)
    stages["write files"] = time.perf_counter() - t

    def ops(f):
        return sum(1 for k in range(f.n_instructions())
                   if f.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST))

    gen = {g.role: g.function for g in codegen.c_functions(res)}["controller"]
    src = files[f"arm{n}.c"]
    # the same arm without its mechanical form: H^-1 symbolic in f and g, the controller through A^-1
    sym_out = {}
    if sym_dir:
        s = arm.system
        plain = es.System(name=f"sym{n}", x=s.x, f=s.f, g=s.g, h=s.h, domain=s.domain, state_names=s.state_names,
                          input_names=s.input_names, output_names=s.output_names)
        t = time.perf_counter()
        res_sym = es.design(plain, spec)
        sym_out["design_s"] = time.perf_counter() - t
        t = time.perf_counter()
        sym_files = codegen.generate(res_sym)
        sym_out["codegen_s"] = time.perf_counter() - t
        write_folder(sym_dir, sym_files, force=True)
        sym_out["ops_design"] = ops(res_sym.controller.controller)
        sym_out["ops_generated"] = ops({g.role: g.function for g in codegen.c_functions(res_sym)}["controller"])
        sym_out["c_bytes"] = len(sym_files[f"sym{n}.c"].encode())
    return {
        "symbolic_inverse": sym_out,
        "stages": stages,
        "maxrss_kib": _peak(),
        "mechanical": lin.mechanical is not None,
        "ops_design": ops(res.controller.controller),
        "ops_generated": ops(gen),
        "angles": trig.trig_angles(gen),
        "c_bytes": len(src.encode()),
        "c_lines": src.count("\n"),
        "sz_w": int(gen.sz_w()),
        "f_ops": ops(ca.Function("f", [arm.system.x], [arm.system.f])),
    }


def main(argv):
    mode = argv[0]
    if mode == "pipeline":
        out = pipeline(argv[1], argv[2])
    elif mode == "imports":
        out = imports()
    elif mode == "scaling":
        out = scaling(int(argv[1]), argv[2], argv[3] if len(argv) > 3 else "")
    else:
        raise SystemExit(f"unknown mode {mode}")
    out["t_start_epoch"] = T_START
    out["in_process_s"] = time.perf_counter() - PC_START
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
