"""The hand-written parts of a generated C folder (helpers of :mod:`esiac_sym.codegen.generate`).

Header, ``<symbol>_eval`` wrappers, example program, Makefile, CMakeLists.txt
and README, rendered from plain Python strings (no template engine): each
function here returns one file's text and depends only on its
:class:`Context`, so the output is deterministic.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .c_literals import c_array, c_number
from .render import render

__all__ = ["Context", "wrappers", "header", "example", "example_inputs", "replay_example", "makefile", "cmake",
           "readme"]

_CASADI_SUFFIXES = ("checkout", "release", "incref", "decref", "n_in", "n_out", "default_in", "name_in",
                    "name_out", "sparsity_in", "sparsity_out", "work", "work_bytes", "SZ_ARG", "SZ_RES",
                    "SZ_IW", "SZ_W")
#: Measured costs fed to the MES in the example, and the Euler step of the continuous MES.
_EXAMPLE_J = (1.0, 0.75, 0.5)
_EXAMPLE_TIMES = (0.0, 0.5, 1.0)
_EXAMPLE_H = 0.01


@dataclass(frozen=True)
class Context:
    """What the file builders need: names, functions, work sizes, versions, the design."""

    name: str
    real: str
    funcs: tuple
    work: Dict[str, Dict[str, int]]
    registers: Dict[int, int]
    tool_version: str
    casadi_version: str
    result: object = field(repr=False)
    uses_sign: bool = False
    #: The runtime's :class:`~esiac_sym.codegen.runtime.RuntimeLayout`, or None (no discrete MES).
    runtime: object = field(default=None, repr=False)

    @property
    def rt(self) -> str:
        return f"{self.name}_real"

    def by_role(self, role: str):
        for g in self.funcs:
            if g.role == role:
                return g
        return None


def _comment(text: str) -> str:
    return str(text).replace("*/", "* /").replace("/*", "/ *")


def _params(ctx: Context, g) -> List[str]:
    """One calling convention for every size: each argument is an array, its length declared (C has no [0])."""
    out = [f"const {ctx.rt}* {n}" if s == 0 else f"const {ctx.rt} {n}[{s}]" for n, s, _ in g.inputs]
    out += [f"{ctx.rt}* {n}" if s == 0 else f"{ctx.rt} {n}[{s}]" for n, s, _ in g.outputs]
    return out


def _eval_signature(ctx: Context, g) -> str:
    return f"int {g.symbol}_eval({', '.join(_params(ctx, g))})"


def wrappers(name: str, funcs) -> str:
    """C definitions of ``<symbol>_eval``: plain arrays in, the CasADi entry point called with stack work arrays."""
    rt = f"{name}_real"
    parts = ["\n/* Plain-array wrappers (esiac_sym): work arrays on the stack, no heap, re-entrant. */\n"]
    ctx = Context(name=name, real="", funcs=funcs, work={}, registers={}, tool_version="", casadi_version="",
                  result=None)
    for g in funcs:
        s = g.symbol
        assign = [f"  arg[{i}] = {n};" for i, (n, _, _) in enumerate(g.inputs)] + \
            [f"  res[{i}] = {n};" for i, (n, _, _) in enumerate(g.outputs)]
        parts.append(render("eval_wrapper.c", signature=_eval_signature(ctx, g), rt=rt, s=s, name=name,
                            assign="".join(a + "\n" for a in assign)))
    return "\n".join(parts)


def _group_declarations(ctx: Context, decls: str) -> Tuple[Dict[str, List[str]], List[str]]:
    groups: Dict[str, List[str]] = {g.symbol: [] for g in ctx.funcs}
    rest: List[str] = []
    for line in decls.splitlines():
        m = re.search(r"\b(" + re.escape(ctx.name) + r"_\w+?)(?:\(|_SZ_\w+ )", line)
        ident = m.group(1) if m else ""
        sym = None
        for g in ctx.funcs:
            if ident == g.symbol or any(ident == f"{g.symbol}_{suf}" for suf in _CASADI_SUFFIXES):
                sym = g.symbol
        (groups[sym] if sym else rest).append(line)
    return groups, [line for line in rest if line.strip()]


def _sizes(ctx: Context) -> List[Tuple[str, int, str]]:
    r = ctx.result
    out = [("NX", r.system.n, "states x"), ("NU", r.system.p, "control inputs u"),
           ("NY", r.system.m, "outputs y"), ("NYD", r.reference.size, "entries of the stacked reference yd"),
           ("NDELTA", r.controller.n_params, "entries of delta_hat")]
    if r.mes is not None:
        out.append(("NMES", len(r.mes.initial_state), "entries of the MES state"))
    return out


def header(ctx: Context, decls: str) -> str:
    """The public header ``<name>.h``."""
    n, rt = ctx.name, ctx.rt
    groups, rest = _group_declarations(ctx, decls)
    blocks = []
    for g in ctx.funcs:
        w = ctx.work[g.symbol]
        width = max(len(f"{a}[{s}]") for a, s, _ in g.inputs + g.outputs)
        args = []
        for kind, items, arr in (("inputs ", g.inputs, "arg"), ("outputs", g.outputs, "res")):
            for i, (a, s, doc) in enumerate(items):
                lead = kind if i == 0 else " " * 7
                args.append(f" *   {lead}  {arr}[{i}]  {f'{a}[{s}]':<{width}}  {_comment(doc)}")
        blocks.append(render("header_function.h", rule="-" * 74, symbol=g.symbol, role=g.role,
                             summary=_comment(g.summary), arguments="\n".join(args), sz_arg=w["sz_arg"],
                             sz_res=w["sz_res"], sz_iw=w["sz_iw"], sz_w=w["sz_w"],
                             declarations="".join(line + "\n" for line in groups[g.symbol]),
                             signature=_eval_signature(ctx, g)))
    return render("header.h", n=n, rt=rt, tool_version=ctx.tool_version, casadi_version=ctx.casadi_version,
                  precision="single" if ctx.real == "float" else "double",
                  ctype="float" if ctx.real == "float" else "double", real_is_float=1 if ctx.real == "float" else 0,
                  sizes="\n".join(f"#define {n}_{key} {value} /* {_comment(what)} */"
                                  for key, value, what in _sizes(ctx)),
                  functions="".join(blocks), casadi_declarations="\n".join(rest))


def example_inputs(ctx: Context) -> Dict[str, object]:
    """The fixed inputs of ``example_<name>``: state, reference (when not generated), estimates."""
    r = ctx.result
    lo, hi = (np.asarray(b, dtype=float) for b in r.system.domain)
    coef = np.array([0.05 * (i % 8 + 1) * (-1) ** i for i in range(r.system.n)])
    x = lo + (hi - lo) * (0.5 + coef)
    x = np.array([float(f"{v:.3g}") if lo[i] <= float(f"{v:.3g}") <= hi[i] else v for i, v in enumerate(x)])
    yd = np.array([0.1 * (j + 1) for j in range(r.reference.size)])
    mes = r.mes
    d0 = np.asarray(mes.initial_delta_hat if mes else np.zeros(r.controller.n_params), dtype=float)
    s0 = np.asarray(mes.initial_state if mes else [], dtype=float)
    return {"x": x, "yd": yd, "delta_hat": d0, "state": s0}


def _cast(v, real):
    return np.asarray(v, dtype=np.float32).astype(float) if real == "float" else np.asarray(v, dtype=float)


def replay_example(ctx: Context, digits: Optional[int] = None) -> List[str]:
    """The lines ``example_<name>`` prints, computed by CasADi in Python.

    Inputs and results are rounded to ``ctx.real`` at every call, as the C program holds them. ``digits``:
    significant digits printed, by default 10 for double and 6 for float (the README's; 17 to compare).
    """
    inp = example_inputs(ctx)
    real = ctx.real
    lines: List[str] = []
    fmt = f"%.{digits if digits is not None else 6 if real == 'float' else 10}g"

    def call(g, values: Dict[str, np.ndarray]):
        args = [_cast(values.get(a, np.zeros(s)), real).reshape(-1) for a, s, _ in g.inputs]
        outs = g.function.call([np.reshape(a, (-1, 1)) if a.size else np.zeros((0, 1)) for a in args])
        outs = [_cast(np.asarray(o, dtype=float).reshape(-1), real) for o in outs]
        text = g.symbol + "".join(f" {a}=[{', '.join(fmt % v for v in arg)}]" for (a, _, _), arg in zip(g.inputs, args))
        text += " ->" + "".join(f" {a}=[{', '.join(fmt % v for v in o)}]" for (a, _, _), o in zip(g.outputs, outs))
        lines.append(text)
        return dict(zip([a for a, _, _ in g.outputs], outs))

    ctrl, ref, cost = ctx.by_role("controller"), ctx.by_role("reference"), ctx.by_role("cost_integrand")
    parts = ctx.by_role("switching_parts")
    vals = {"x": inp["x"], "yd": inp["yd"], "delta_hat": inp["delta_hat"]}
    for t in _EXAMPLE_TIMES:
        vals["t"] = np.array([t])
        if ref is not None:
            vals["yd"] = call(ref, vals)["yd"]
        call(ctrl, vals)
        if parts is not None:
            call(parts, vals)
        call(cost, vals)
    state = inp["state"]
    step, rhs = ctx.by_role("mes_step"), ctx.by_role("mes_rhs")
    for k, J in enumerate(_EXAMPLE_J):
        if step is not None:
            out = call(step, {"k": np.array([float(k)]), "J": np.array([J]), "state": state})
            state, vals["delta_hat"] = out["state_next"], out["delta_hat"]
        elif rhs is not None:
            vals["t"] = _cast([_EXAMPLE_H], real) * k
            out = call(rhs, {"t": vals["t"], "J": np.array([J]), "state": state})
            state = _cast(state + _cast(_EXAMPLE_H, real) * out["dstate"], real)
            vals["delta_hat"] = out["delta_hat"]
    if step is not None and rhs is not None:  # one call of the continuous law at t = 0
        vals["t"] = _cast([0.0], real)
        # its delta_hat overwrites the step's, as in the C program (one array per argument name)
        vals["delta_hat"] = call(rhs, {"t": vals["t"], "J": np.array([_EXAMPLE_J[-1]]), "state": state})["delta_hat"]
    if step is not None or rhs is not None:
        call(ctrl, vals)
    if ctx.runtime is not None:
        lines += _replay_runtime(ctx, inp, fmt)
    return lines


def _replay_runtime(ctx: Context, inp, fmt: str) -> List[str]:
    """The runtime lines of the example, from the design's functions (x held, the default configuration).

    Vectorized over the cycle's samples (the default configuration has no rate limit, and with ``x`` held
    ``u`` and ``F`` depend on the sample only through ``yd(t)``); the semantics are
    :class:`~esiac_sym.codegen.runtime.PyRuntime`'s (the tests compare both with the C).
    """
    import math

    from .runtime import cycle_cost

    lay, real, out, res = ctx.runtime, ctx.real, [], ctx.result
    x = _cast(inp["x"], real)
    T_s = float(_cast([lay.T_s], real)[0])
    N = lay.samples
    ts = _cast(np.arange(N) * T_s, real)
    if lay.symbolic_reference:
        yd = np.array(res.reference.generator.map(N)(ts[None, :]), dtype=float)
    else:
        yd = np.tile(_cast(inp["yd"], real)[:, None], (1, N))
    F = np.array(res.cost_integrand.map(N)(np.tile(x[:, None], (1, N)), yd), dtype=float).ravel()
    J = cycle_cost(F.sum(), F[0], F[-1], T_s)
    p = np.concatenate([lay.mes_values, lay.lo, lay.hi])
    d0 = np.clip(np.asarray(lay.delta0, dtype=float), lay.lo, lay.hi)
    _, d1 = (np.asarray(v, dtype=float).ravel() for v in lay.step.function(0.0, J, np.asarray(lay.mes_state0), p))
    lo, hi = np.asarray(lay.u_min), np.asarray(lay.u_max)

    def u_at(j, d):
        ydj = yd[:, j % N]
        return np.clip(np.asarray(res.controller.controller(x, ydj, d), dtype=float).ravel(), lo, hi)

    for j in _example_runtime_samples(ctx):
        end = j == N - 1
        d_in = d0 if j < N else d1
        st = 1 if end else 0
        vals = [("status", [float(st)]), ("u", u_at(j, d_in)), ("delta_hat", d1 if j >= N - 1 else d0),
                ("J", [J if j >= N - 1 else math.nan]), ("cycles", [1.0 if j >= N - 1 else 0.0])]
        t = float(ts[j % N])
        text = f"{ctx.name}_esiac_step t=[{fmt % t}] x=[{', '.join(fmt % v for v in x)}] ->"
        text += "".join(f" {a}=[{', '.join(fmt % v for v in _cast(o, real))}]" for a, o in vals)
        out.append(text)
    return out


def _variables(ctx: Context) -> Dict[str, int]:
    sizes: Dict[str, int] = {}
    for g in ctx.funcs:
        for a, s, _ in g.inputs + g.outputs:
            if sizes.setdefault(a, s) != s:
                from .errors import CodegenError

                raise CodegenError(f"argument {a} has size {sizes[a]} in one generated function and {s} in another")
    return sizes


def example(ctx: Context) -> str:
    """``example_<name>.c``: a few controller and MES steps on fixed inputs, printed."""
    n, rt, real = ctx.name, ctx.rt, ctx.real
    inp = example_inputs(ctx)
    ctrl, ref, cost = ctx.by_role("controller"), ctx.by_role("reference"), ctx.by_role("cost_integrand")
    step, rhs = ctx.by_role("mes_step"), ctx.by_role("mes_rhs")
    has_mes = step is not None or rhs is not None
    digits = 9 if real == "float" else 17
    sizes = _variables(ctx)
    called = {a for g in ctx.funcs if g.role != "mes_update" for a, _, _ in g.inputs + g.outputs}
    sizes = {a: s for a, s in sizes.items() if a in called}  # mes_update is the runtime's (called below through it)
    out = []
    if "t" in sizes:
        out.append(f"  const {rt} times[{len(_EXAMPLE_TIMES)}] = {c_array(_EXAMPLE_TIMES, real)};")
    if has_mes:
        out.append(f"  const {rt} costs[{len(_EXAMPLE_J)}] = {c_array(_EXAMPLE_J, real)};")
    if rhs is not None and step is None:  # the example integrates mes_rhs only when there is no mes_step
        out.append(f"  const {rt} h = {c_number(_EXAMPLE_H, real)};")
    for a, s in sorted(sizes.items()):  # every variable an array, whatever its length: one shape of call
        out.append(f"  {rt} {a}[{max(s, 1)}] = {c_array(inp.get(a, np.zeros(0)), real)};")
    out += [f"  int i, {'j, ' if has_mes else ''}status = 0;", ""]

    def call(g, indent):
        args = [a for a, _, _ in g.inputs + g.outputs]
        seq = [f"{indent}status |= {g.symbol}_eval({', '.join(args)});", f'{indent}printf("{g.symbol}");']
        seq += [f'{indent}print_vector("{a}", {a}, {s});' for a, s, _ in g.inputs]
        seq.append(f'{indent}printf(" ->");')
        seq += [f'{indent}print_vector("{a}", {a}, {s});' for a, s, _ in g.outputs]
        seq.append(f'{indent}printf("\\n");')
        return seq

    out.append(f"  for (i = 0; i < {len(_EXAMPLE_TIMES)}; ++i) {{")
    if "t" in sizes:
        out.append("    t[0] = times[i];")
    if ref is not None:
        out += call(ref, "    ")
    parts = ctx.by_role("switching_parts")
    out += call(ctrl, "    ") + (call(parts, "    ") if parts is not None else []) + call(cost, "    ") + ["  }"]
    if has_mes:
        out.append(f"  for (i = 0; i < {len(_EXAMPLE_J)}; ++i) {{")
        out.append("    J[0] = costs[i];")
        if step is not None:
            out.append(f"    k[0] = ({rt})i;")
            out += call(step, "    ")
            out.append(f"    for (j = 0; j < {n}_NMES; ++j) state[j] = state_next[j];")
        else:
            out.append(f"    t[0] = h * ({rt})i;")
            out += call(rhs, "    ")
            out.append(f"    for (j = 0; j < {n}_NMES; ++j) state[j] += h * dstate[j]; /* explicit Euler */")
        out.append("  }")
        if step is not None and rhs is not None:  # one call of the continuous law at t = 0
            out.append(f"  t[0] = {c_number(0.0, real)};")
            out += call(rhs, "  ")
        out += call(ctrl, "  ")
    if ctx.runtime is not None:
        out += _example_runtime(ctx, digits)
    return render("example.c", n=n, rt=rt, digits=digits,
                  runtime_include=f'#include "{n}_esiac.h"\n' if ctx.runtime is not None else "",
                  body="".join(line + "\n" for line in out))


def _example_runtime_samples(ctx: Context) -> Tuple[int, ...]:
    """The samples of the example's runtime run it prints: the first, a cycle's last two, the next cycle's first."""
    n = ctx.runtime.samples
    return tuple(sorted({0, max(n - 2, 0), n - 1, n}))


def _example_runtime(ctx: Context, digits: int) -> List[str]:
    """The example's runtime part: the design's configuration, x fixed, one cycle and one sample more."""
    n, rt, lay = ctx.name, ctx.rt, ctx.runtime
    p = f"{n}_esiac_"
    N = n.upper()
    yd = "NULL" if lay.symbolic_reference else "yd"
    shown = " || ".join(f"j == {j}" for j in _example_runtime_samples(ctx))
    return render("example_runtime.c", p=p, rt=rt, N=N, samples=lay.samples, yd=yd, shown=shown, nx=lay.nx,
                  nu=lay.nu, ndelta=lay.ndelta).splitlines()


def _flags(ctx: Context) -> str:
    # -fno-math-errno: the code never reads errno, and clang fuses sin and cos of one angle into one sincos
    # only without it (gcc does either way)
    return "-std=c99 -O2 -fno-math-errno -Wall -Wextra -Wpedantic" + \
        (" -Wdouble-promotion" if ctx.real == "float" else "")


def makefile(ctx: Context) -> str:
    """A POSIX-make Makefile: ``lib<name>.a``, ``example_<name>``, ``run``, ``clean``."""
    n = ctx.name
    objs, headers, rt_rule = f"{n}.o", f"{n}.h", ""
    if ctx.runtime is not None:
        objs += f" {n}_esiac.o"
        headers += f" {n}_esiac.h"
        rt_rule = (f"\n{n}_esiac.o: {n}_esiac.c {n}_esiac.h {n}.h\n"
                   f"\t$(CC) $(CPPFLAGS) $(CFLAGS) -c -o {n}_esiac.o {n}_esiac.c\n")
    return render("Makefile", n=n, cflags=_flags(ctx), rt_rule=rt_rule, objs=objs, headers=headers)


def cmake(ctx: Context) -> str:
    """``CMakeLists.txt``: static library target ``<name>`` and ``example_<name>``."""
    n = ctx.name
    warn = _flags(ctx).replace("-std=c99 -O2 ", "")  # the standard and -O come from CMake's own settings
    return render("CMakeLists.txt", n=n, runtime_source=f" {n}_esiac.c" if ctx.runtime is not None else "",
                  warn=warn)


def _stack_bytes(ctx: Context, g, index: int) -> int:
    size = 4 if ctx.real == "float" else 8
    w = ctx.work[g.symbol]
    regs = ctx.registers.get(index, 0)
    return regs * size + w["sz_w"] * size + w["sz_iw"] * 8 + (w["sz_arg"] + w["sz_res"]) * 8


def _runtime_rows(ctx: Context) -> str:
    if ctx.runtime is None:
        return ""
    n = ctx.name
    return (f"\n| `{n}_esiac.h`, `{n}_esiac.c` | the runtime: the whole adaptive loop (controller, cycle cost, MES "
            "update, saturation, fault handling) in one fixed-size context, called once per sample |")


def _readme_runtime(ctx: Context) -> str:
    """The README's runtime section (None without a discrete MES)."""
    lay = ctx.runtime
    if lay is None:
        return ""
    from .runtime import STATUS

    n, rt = ctx.name, ctx.rt
    p = f"{n}_esiac_"
    codes = "\n".join(f"| `{n.upper()}_ESIAC_{nm}` | {v} | {m} |" for nm, v, m in STATUS)
    yd = "NULL" if lay.symbolic_reference else "yd"
    return render("README_runtime.md", n=n, p=p, context_bytes=lay.context_bytes(ctx.real),
                  lay_T_s_g=format(lay.T_s, 'g'), lay_samples=lay.samples, lay_t_f_g=format(lay.t_f, 'g'),
                  lay_variant=lay.variant, rt=rt, NAME=n.upper(), yd=yd, codes=codes)


def readme(ctx: Context) -> str:
    """``README.md`` of the folder: files, how to call, work arrays, re-entrancy, memory, versions."""
    n, rt, r = ctx.name, ctx.rt, ctx.result
    ctype = "float" if ctx.real == "float" else "double"
    precision = "single precision" if ctype == "float" else "double precision"
    single_note = " and single precision" if ctype == "float" else ""
    rows = []
    for i, g in enumerate(ctx.funcs):
        ins = ", ".join(f"`{a}[{s}]`" for a, s, _ in g.inputs)
        outs = ", ".join(f"`{a}[{s}]`" for a, s, _ in g.outputs)
        rows.append(f"| `{g.symbol}` | {g.role} | {ins} | {outs} | {_stack_bytes(ctx, g, i)} |")
    ctrl = ctx.by_role("controller")
    ex_args = ", ".join(a for a, _, _ in ctrl.inputs)
    out_args = ", ".join(a for a, _, _ in ctrl.outputs)
    sizes = _variables(ctx)
    scalars = [a for a in ("t", "k", "J", "F") if sizes.get(a) == 1] or ["t"]
    first = scalars[0]
    ones = ", ".join(f"`{a}`" for a in scalars[:-1]) + (" or " if len(scalars) > 1 else "") + f"`{scalars[-1]}`"
    assign = " ".join([f"arg[{i}] = {a};" for i, (a, _, _) in enumerate(ctrl.inputs)]
                      + [f"res[{i}] = {a};" for i, (a, _, _) in enumerate(ctrl.outputs)])
    expected = "\n".join(replay_example(ctx))
    sign_note = (
        "`sign` is CasADi's `x < 0 ? -1 : x > 0 ? 1 : x`: 0 at 0 as in the paper (and -0 at -0), NaN at NaN, so a\n"
        "NaN in the inputs propagates to `u` instead of being hidden. `sign` is discontinuous: where\n"
        "`w = Bt' P z` is within rounding of 0, two correct builds (double and float, or two compilers with\n"
        "different contraction settings) may pick different signs and their `u` differ by the switching term."
    ) if ctx.uses_sign else "This design's code calls no `sign`: the controller is continuous in its inputs."
    single = ""
    if ctx.real == "float":
        phase = ""
        mes = r.mes
        if mes is not None:
            w_max = max(dict(mes.params)["omega"])
            if mes.kind == "discrete":
                rate, what, per, after = w_max * mes.t_f, "`omega_i t_f k`", "cycle", "cycles"
            else:
                rate, what = w_max, "`omega_i t`"
                per, after = (r.system.time_unit, r.system.time_unit) if r.system.time_unit else \
                    ("time unit", "time units")
            phase = (
                f"\nThe MES dither phase {what} is formed in single precision, so its absolute error grows like\n"
                f"`|phase| * 6e-8` rad: here {rate:.4g} rad per {per}, "
                f"i.e. about {rate * 1000 * 2 ** -24:.2g} rad "
                f"after 1000 {after}. A phase error e scales the averaged demodulation by about cos e, negligible\n"
                "while e is small; for very long runs use a double build of the estimator (it runs once per cycle,\n"
                "cheap even in software floating point)."
            )
        single = render("README_single.md", n=n, phase=phase)
    return render("README.md", n=n, ctx_tool_version=ctx.tool_version, ctx_casadi_version=ctx.casadi_version,
                  precision=precision, r_controller_case=r.controller.case, r_controller_equation=r.controller.equation,
                  single_note=single_note, runtime_rows=_runtime_rows(ctx), cflags=_flags(ctx),
                  function_rows=chr(10).join(rows), ctrl_symbol=ctrl.symbol, ex_args=ex_args, out_args=out_args, rt=rt,
                  ctype=ctype, ones=ones, first=first, assign=assign, sign_note=sign_note, single=single,
                  runtime_section=_readme_runtime(ctx), digits="6" if ctype == "float" else "10", expected=expected)
