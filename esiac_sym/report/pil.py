"""Report stage: the processor-in-the-loop report (``reports/pil/<name>/report.md``) from its record."""

from __future__ import annotations

from typing import List

__all__ = ["pil_markdown"]

#: The goals of the runtime on a Cortex-M4F (the issue's; checked in the report, not asserted).
GOALS = {"controller_instructions": 300, "step_over_controller": 1.2, "flash_bytes": 16 * 1024, "ram_bytes": 1024}


def _n(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _ins(d) -> str:
    return "n/a" if not d else f"{_n(d['median'])} (min {_n(d['min'])}, max {_n(d['max'])}, {d['calls']} calls)"


def pil_markdown(rep: dict) -> str:
    """``report.md`` of :func:`esiac_sym.workflow.stages.run_pil`'s record."""
    name = rep["model"]
    tc = rep["toolchain"]
    L: List[str] = [
        f"# {name}: the runtime on a Cortex-M4F (processor in the loop)", "",
        f"`{name}_esiac_step` cross-compiled by {tc.get('gcc', '')} ({' '.join(rep['cpu_flags'])} {rep['opt']}, "
        f"newlib nano) and run on QEMU's `{rep['board']}` board ({tc.get('qemu', '')}) with semihosting, fed the "
        f"{rep['steps']} recorded states of a host sampled run of scenario `{rep['scenario']}` (T_s = "
        f"{_n(rep['T_s'])}: a cycle, its MES update, and 40 samples more), compared with the same driver built "
        "for the host in the same precision.", "",
        "Instructions are counted exactly per call by a QEMU TCG plugin (from the function's entry to its "
        "return, every callee included): **they count instructions, not cycles** (QEMU models no pipeline, "
        "flash wait states or FPU latencies).", "",
    ]
    rows = []
    for real in ("float", "double"):
        r = rep.get(real)
        if not r:
            continue
        v = r["versus_host"]
        rows.append((real, r, v))
        L += [f"## {real}", "",
              f"- target against host {real}: status codes {'equal' if v['status_equal'] else '**differ**'}; "
              f"largest deviation relative to each output's scale: u {_n(v['u'])}, delta_hat {_n(v['delta_hat'])}, "
              f"J {_n(v['J'])} ({'within' if v['passed'] else '**outside**'} 1e-05)",
              f"- instructions per step without the MES update: {_ins(r['instructions_per_step'])}",
              f"- instructions per step with the MES update (the cycle's last sample): "
              f"{_ins(r['instructions_per_step_with_update'])}",
              f"- instructions per call of the bare controller (`{name}_controller_eval`): "
              f"{_ins(r['instructions_per_controller_call'])}; with the reference evaluated first (what a program "
              f"without the runtime calls per sample): {_ins(r['instructions_per_reference_and_controller_call'])}",
              f"- step over reference and controller: {_n(r['step_over_reference_and_controller'])}; step over the "
              f"bare controller: "
              f"{_n(r['instructions_per_step']['median'] / r['instructions_per_controller_call']['median'])}",
              f"- flash: the runtime's own symbols ({name}_*) {r['flash_bytes_runtime_symbols']} B, the libm and "
              f"libgcc functions they use {r['flash_bytes_libm_and_libgcc']} B "
              f"({', '.join(sorted(r['libm_and_libgcc_symbols']))}); the whole test program (driver, newlib's stdio "
              f"and semihosting included) {r['flash_bytes_program']} B",
              f"- RAM: the context {r['context_bytes']} B; the step's stack {r['stack_bytes_call_graph']} B worst "
              f"case through the call graph (gcc -fcallgraph-info, newlib functions bounded from their "
              f"disassembly; path {' -> '.join(r['stack_path'])}), {_n(r['stack_bytes_painted'])} B painted over "
              f"this run; context plus worst stack {r['ram_bytes_runtime']} B",
              ""]
    L += ["## Against the goals", "",
          "| build | controller instructions (goal <= 300) | step / controller (goal <= 1.2) | flash B (goal < 16384) "
          "| RAM B (goal < 1024) |", "|---|---|---|---|---|"]
    for real, r, _ in rows:
        ctrl = r["instructions_per_controller_call"]["median"]
        ratio = r["instructions_per_step"]["median"] / ctrl
        flash = r["flash_bytes_runtime_symbols"] + r["flash_bytes_libm_and_libgcc"]

        def mark(val, goal, below=False):
            ok = val < goal if below else val <= goal
            return f"{_n(val)} ({'met' if ok else 'missed'})"
        L.append(f"| {real} | {mark(ctrl, GOALS['controller_instructions'])} | "
                 f"{mark(ratio, GOALS['step_over_controller'])} | {mark(flash, GOALS['flash_bytes'], True)} | "
                 f"{mark(r['ram_bytes_runtime'], GOALS['ram_bytes'], True)} |")
    L += ["", "Double on this FPU (single precision only) is soft-float: libgcc's `__aeabi_d*` routines.", ""]
    return "\n".join(L)
