"""Codegen stage: embeddable C for the ISS controller, the MES estimator, the cost and the reference.

:func:`generate` turns a :class:`~esiac_sym.DesignResult` into the files of
``generated/<name>/`` (a mapping *relative name -> text*, nothing written):

* ``<name>.c``: CasADi's code generator output for the functions below,
  post-processed (:mod:`esiac_sym.codegen.c_rewrite`) to build warning-free under
  ``-std=c99 -Wall -Wextra -Wpedantic -Werror`` with gcc and clang (and
  ``-Wdouble-promotion`` for ``real="float"``), plus ``<symbol>_eval`` wrappers
  that take plain arrays, every argument an array whatever its length
  (``const <name>_real t[1]`` for a scalar);
* ``<name>.h``: the one public header, a comment per argument (size, layout,
  the model's units of each entry where it states them);
* ``Makefile``, ``CMakeLists.txt``: a static library ``lib<name>.a`` and
  ``example_<name>``; ``example_<name>.c``: a few controller and MES steps on
  fixed inputs;
* ``manifest.json``: model, relative degree, units (state, input, output,
  time; ``""`` where the model states none) and input limits, gains, ``P``
  and, per C symbol, its role, inputs and outputs (name, size) and work sizes;
* ``README.md``: calling convention, work arrays, re-entrancy, memory, versions.

Roles and the CasADi functions they come from (all read from the design,
nothing re-derived):

=================  ==========================================  ===================================
role               C symbol                                    source
=================  ==========================================  ===================================
``controller``     ``<name>_controller``                        ``result.controller.controller``, eq. full
``switching_parts`` ``<name>_switching_parts``                  ``result.controller.switched``: ``u_c``,
                                                               ``U``, ``s`` with ``u = u_c + U sign(s)``
                                                               (exact-sign laws only)
``mes_step``       ``<name>_mes_step``                          ``result.mes.step`` (discrete MES)
``mes_rhs``        ``<name>_mes_rhs``                           ``result.mes.rhs`` with ``.output`` as
                                                               a second output ``delta_hat``
``cost_integrand`` ``<name>_cost_integrand``                    ``result.cost_integrand``, eq. cost
``reference``      ``<name>_reference``                         ``result.reference.generator``
=================  ==========================================  ===================================

Before generation each function's graph is simplified
(:func:`esiac_sym.codegen.trig.simplify_trig`, ``optimize=False`` to skip): ``sin``
and ``cos`` of sums of state entries (the manipulator's ``cos(q1 + q2)``) are
rebuilt from ``sin``/``cos`` of the single entries by the angle-sum formulas
when that needs fewer distinct angles, and common subexpressions are merged
(CasADi's SX graphs repeat them). gcc then computes each angle with one
``sincos`` call (double); a float build calls its own static
``<name>_casadi_sincosf`` instead (one argument reduction on any libm, see
:func:`esiac_sym.codegen.c_rewrite.fuse_sincosf`). Results agree with the design's CasADi evaluation to rounding
(a few ulp where an angle sum was rewritten, bit for bit elsewhere).

Every C symbol starts with ``<name>_``: CasADi's own helpers (``casadi_f0``,
``casadi_sign``, sparsity arrays) expand to ``<name>_casadi_f0`` ... through
its ``CASADI_PREFIX`` macro (CasADi's default ``<name>_f0`` could meet a public
``<name>_<role>``) and are ``static`` (``static_aux``), so two models link
into one program. ``sign`` is CasADi's ``x < 0 ? -1 : x > 0 ? 1 : x``:
0 at 0 as in the paper (``-0`` at ``-0``) and NaN at NaN, exactly like the
CasADi evaluation in Python.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import casadi as ca

from ..artifacts import dumps_json
from ..errors import CodegenError
from ..version import __version__
from ..model.system import json_float
from ..synthesis.estimator.mes import parametric_step
from . import folder_files as cfiles, c_rewrite as post, runtime as cruntime, trig

__all__ = ["ROLES", "REALS", "CASADI_INT", "GeneratedFunction", "c_functions", "generate", "generate_source"]

_log = logging.getLogger(__name__)

#: Roles of the generated functions, in header order.
ROLES = ("controller", "switching_parts", "reference", "cost_integrand", "mes_step", "runtime_core", "mes_update",
         "mes_rhs")
#: Accepted values of ``real``.
REALS = ("double", "float")
#: C type of CasADi's integer arguments (work sizes, sparsity): CasADi's default.
CASADI_INT = "long long int"

_CASADI_REAL_BLOCK = "#ifndef casadi_real\n#define casadi_real {real}\n#endif\n"
_CASADI_INT_BLOCK = "#ifndef casadi_int\n#define casadi_int " + CASADI_INT + "\n#endif\n"


@dataclass(frozen=True)
class GeneratedFunction:
    """One generated C entry point: its role, symbol, CasADi function and argument docs.

    ``inputs`` and ``outputs`` hold ``(name, size, description)``; ``function``
    is the design's function renamed to ``symbol`` (simplified as the module
    docstring says, unless ``optimize=False``).
    """

    role: str
    symbol: str
    summary: str
    inputs: Tuple[Tuple[str, int, str], ...]
    outputs: Tuple[Tuple[str, int, str], ...]
    function: ca.Function = field(repr=False)

    def manifest_entry(self, work: Dict[str, int]) -> dict:
        return {
            "role": self.role,
            "inputs": [{"name": n, "size": s} for n, s, _ in self.inputs],
            "outputs": [{"name": n, "size": s} for n, s, _ in self.outputs],
            "work": dict(work),
        }


def _renamed(f: ca.Function, symbol: str, extra: Optional[Tuple[ca.Function, List[int], str]] = None,
             optimize: bool = True) -> ca.Function:
    """``f`` under the name ``symbol`` (and, optionally, one more output from another function).

    With ``optimize``, sines and cosines of angle sums are rewritten and common
    subexpressions merged (:func:`esiac_sym.codegen.trig.simplify_trig`).
    """
    if not f.is_a("SXFunction"):
        raise CodegenError(f"{f.name()}: expected an SX function from the design, got {f.class_name()}")
    args = f.sx_in()
    outs = list(f.call(args))
    names_out = list(f.name_out())
    if extra is not None:
        g, which, oname = extra
        outs.append(g.call([args[i] for i in which])[0])
        names_out.append(oname)
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense() or f.size2_in(i) > 1:
            raise CodegenError(f"{f.name()}: input {f.name_in(i)} must be a dense column vector")
    g = ca.Function(symbol, args, outs, list(f.name_in()), names_out)
    return trig.simplify_trig(g) if optimize else g


def _layout(names, units=None) -> str:
    """``[q1, q2]``, or with units ``[q1 (rad), q2]`` (an entry without a unit stands alone)."""
    units = units if units is not None else ("",) * len(names)
    return "[" + ", ".join(f"{n} ({u})" if u else n for n, u in zip(names, units)) + "]"


def _factor(unit: str) -> str:
    """``unit`` as one factor of a quotient: ``rad`` as it is, ``N m`` or ``m/s`` in parentheses."""
    return unit if re.fullmatch(r"[A-Za-z0-9_.%\u00b0\u00b5]+", unit) else f"({unit})"


def _derivative_unit(unit: str, time_unit: str, order: int) -> str:
    """Unit of the ``order``-th time derivative of a quantity in ``unit``: ``rad``, ``rad/s``, ``rad/s^2``...

    Empty when the quantity or time has no unit (an unstated unit is not made up).
    """
    if order == 0 or not unit:
        return unit
    if not time_unit:
        return ""
    return f"{_factor(unit)}/{_factor(time_unit)}" + (f"^{order}" if order > 1 else "")


def _reference_units(result) -> Tuple[str, ...]:
    """Unit of each entry of the stacked ``yd``: output i, then its derivatives up to r_i."""
    sysm = result.system
    units = tuple(_derivative_unit(u, sysm.time_unit, k)
                  for u, r in zip(sysm.output_units, result.linearization.relative_degree) for k in range(int(r) + 1))
    if len(units) != len(result.reference.layout):
        raise CodegenError(f"internal: yd has {len(result.reference.layout)} entries but the relative degree "
                           f"gives {len(units)}")
    return units


def _limits_text(sysm) -> str:
    """``; limits tau1 [-50, 50] N m, ... (the controller does not saturate)``, or empty without limits."""
    if sysm.input_limits is None:
        return ""
    parts = [f"{n} [{lo:.12g}, {hi:.12g}]" + (f" {u}" if u else "")
             for n, u, lo, hi in zip(sysm.input_names, sysm.input_units, *sysm.input_limits)]
    return f"; limits {', '.join(parts)} (the controller does not saturate)"


def _delta_text(result) -> str:
    c = result.controller
    sysm = result.system
    names = sysm.output_names
    if c.case == "case1":
        units = [_derivative_unit(u, sysm.time_unit, int(r))
                 for u, r in zip(sysm.output_units, result.linearization.relative_degree)]
        unit_note = ", each in the unit of y_i^(r_i)" if any(units) else ""
        return f"estimate of Delta(t), one entry per output {_layout(names, units)} (eq. case1{unit_note})"
    if c.case == "nominal":
        return "empty (nominal design, no uncertainty): pass NULL"
    if c.case == "parameters":
        par = sysm.parameters
        return (f"estimate of the model's physical parameters {_layout(par.names, par.units)} (PhysicalParameters: "
                "the inverse dynamics evaluated at them)")
    m = len(names)
    return {
        "diagonal": f"diagonal of the {m}x{m} estimate Delta^ = diag(delta_hat)",
        "full": f"the {m}x{m} estimate Delta^ by rows: [D11, D12, ..., D{m}{m}]",
        "scalar": f"Delta^ = delta_hat[0] * I ({m}x{m})",
    }.get(c.structure, "parameters of the custom structure Delta^(delta_hat)")


def _arg_docs(result, role: str, f: ca.Function, out: bool) -> Tuple[Tuple[str, int, str], ...]:
    sysm = result.system
    mes = result.mes
    ref_layout = _layout(result.reference.layout, _reference_units(result))
    init = "" if mes is None else f"; initial value {list(mes.initial_state)}"
    layout = "" if mes is None or mes.state_layout is None else f"; {mes.state_layout}"
    common = {
        "x": f"state {_layout(sysm.state_names, sysm.state_units)}",
        "yd": f"stacked reference, for each output y_i then its derivatives up to r_i: {ref_layout}",
        "delta_hat": _delta_text(result),
        "u": f"control input u = u_n + u_r {_layout(sysm.input_names, sysm.input_units)}{_limits_text(sysm)}",
        "y": f"output y {_layout(sysm.output_names, sysm.output_units)}",
        "t": f"time ({sysm.time_unit})" if sysm.time_unit else "time (the model's time unit)",
        "F": "integrand F(z) of the learning cost J = int_0^t_f F dt (eq. cost); accumulate it over a cycle",
        "J": "learning cost J of the cycle just finished (eq. cost)" if role in ("mes_step", "mes_update")
        else "current value of the cost signal J (eq. cost)",
        "k": "iteration (cycle) index k = 0, 1, 2, ... as a real number",
        "state": f"estimator state ({mes.equation if mes else ''}{layout}){init}",
        "state_next": "estimator state for cycle k + 1",
        "dstate": "time derivative of the estimator state",
        "u_c": f"the control without the switching term (sign(s) = 0) {_layout(sysm.input_names, sysm.input_units)}",
        "U": "column-major p x m matrix multiplying sign(s): u = u_c + U sign(s) exactly",
        "s": "switching function s = w = Bt' P z (one entry per output)",
    }
    if role == "mes_update":
        lay = parametric_step(mes)
        blocks, off = [], 0
        for nm, size in lay.layout:
            blocks.append(f"{nm} [{off}..{off + size - 1}]" if size > 1 else f"{nm} [{off}]")
            off += size
        common["p"] = (f"the estimator's constants, then the box on delta_hat (-inf/inf: none): {', '.join(blocks)}; "
                       f"the design's values {[float(v) for v in lay.values]}")
    if role in ("mes_step", "mes_update"):
        common["delta_hat"] = "estimate for cycle k + 1: the controller's delta_hat during the next cycle"
    elif role == "mes_rhs":
        common["delta_hat"] = "current estimate (dither included): the controller's delta_hat at time t"
    n = f.n_out() if out else f.n_in()
    docs = []
    for i in range(n):
        name = f.name_out(i) if out else f.name_in(i)
        size = (f.numel_out(i) if out else f.numel_in(i))
        docs.append((name, int(size), common.get(name, ("output " if out else "input ") + name)))
    return tuple(docs)


def _runtime_core(result) -> ca.Function:
    """``(t, x, delta_hat) -> (yd, u, F)`` (generated reference) or ``(x, yd, delta_hat) -> (u, F)``."""
    x = result.system.x
    dh = ca.SX.sym("delta_hat", result.controller.n_params)
    gen = result.reference.generator
    if gen is not None:
        t = ca.SX.sym("t")
        yd = gen(t)
        ins, names = [t, x, dh], ["t", "x", "delta_hat"]
        outs, onames = [yd], ["yd"]
    else:
        yd = ca.SX.sym("yd", result.reference.size)
        ins, names, outs, onames = [x, yd, dh], ["x", "yd", "delta_hat"], [], []
    outs += [result.controller.controller(x, yd, dh), result.cost_integrand(x, yd)]
    return ca.Function("runtime_core", ins, outs, names, onames + ["u", "F"])


def c_functions(result, optimize: bool = True) -> Tuple[GeneratedFunction, ...]:
    """The functions :func:`generate` emits for ``result``, in header order.

    Parameters
    ----------
    result : DesignResult
    optimize : bool
        Rewrite ``sin``/``cos`` of angle sums by the angle-sum formulas and
        merge common subexpressions before generation
        (:func:`esiac_sym.codegen.trig.simplify_trig`); False hands CasADi the
        design's graphs as they are.

    Returns
    -------
    tuple of GeneratedFunction
    """
    name = result.system.name
    ctrl = result.controller
    found: List[Tuple[str, ca.Function, str]] = [
        ("controller", _renamed(ctrl.controller, f"{name}_controller", optimize=optimize),
         f"u = u_n + u_r (eq. full): nominal eq. norm plus the robust term of {ctrl.equation}"),
    ]
    if ctrl.switched is not None:
        found.append(("switching_parts", _renamed(ctrl.switched, f"{name}_switching_parts", optimize=optimize),
                      f"the parts of the exact-sign law of {ctrl.equation}, u = u_c + U sign(s): what a set-valued "
                      "(implicit) discretization of the sign needs (the software-in-the-loop twin of the Filippov "
                      "integrator runs on it)"))
    if result.reference.generator is not None:
        found.append(("reference", _renamed(result.reference.generator, f"{name}_reference", optimize=optimize),
                      "the reference y_d(t) and its derivatives, stacked as the controller's yd"))
    found.append(("cost_integrand", _renamed(result.cost_integrand, f"{name}_cost_integrand", optimize=optimize),
                  "the cost integrand F(z(x, yd)) of J = int_0^t_f F dt (eq. cost)"))
    mes = result.mes
    if mes is not None and mes.step is not None:
        found.append(("mes_step", _renamed(mes.step, f"{name}_mes_step", optimize=optimize),
                      f"one iteration of the MES estimator, {mes.equation}: called once per cycle of t_f = "
                      f"{mes.t_f:g} with the cost J of the cycle"))
    if mes is not None and mes.step is not None and mes.kind == "discrete":
        found.append(("runtime_core", _renamed(_runtime_core(result), f"{name}_runtime_core", optimize=optimize),
                      "what the runtime evaluates at every sample, in one function (shared subexpressions, one "
                      "call): the reference (when generated), the controller and the cost integrand"))
        found.append(("mes_update", _renamed(parametric_step(mes).function, f"{name}_mes_update", optimize=optimize),
                      "mes_step with the estimator's constants and the box on delta_hat as an input p: what the "
                      f"runtime ({name}_esiac.c) calls, so that its configuration retunes the MES without "
                      "regenerating; with the design's p it computes what mes_step computes"))
    if mes is not None and mes.rhs is not None:
        if mes.output is None:
            raise CodegenError("the continuous MES has a right-hand side but no output function")
        found.append(("mes_rhs", _renamed(mes.rhs, f"{name}_mes_rhs", (mes.output, [0, 1], "delta_hat"), optimize),
                      f"right-hand side of the continuous MES estimator, {mes.equation}, and its estimate "
                      "delta_hat(t, state): integrate dstate on target"))
    return tuple(
        GeneratedFunction(role=role, symbol=f.name(), summary=summary, inputs=_arg_docs(result, role, f, False),
                          outputs=_arg_docs(result, role, f, True), function=f)
        for role, f, summary in found
    )


def _check_real(real: str) -> str:
    if real not in REALS:
        raise CodegenError(f"real must be one of {', '.join(REALS)}, got {real!r}")
    return real


_SZ = re.compile(r"^#define (\w+)_SZ_(ARG|RES|IW|W) (\d+)$", re.M)


def generate_source(name: str, functions, real: str = "double",
                    pair_trig: bool = False) -> Tuple[str, Dict[str, Dict[str, int]], str]:
    """Run CasADi's code generator on ``functions`` and post-process the C file.

    Parameters
    ----------
    name : str
        Model name: file ``<name>.c``, header ``<name>.h``, prefix ``<name>_``.
    functions : sequence of casadi.Function
        SX functions already named ``<name>_<role>``.
    real : {"double", "float"}
    pair_trig : bool
        Generate without register reuse (``live_variables=False``) and put
        ``sin`` and ``cos`` of each angle next to each other
        (:func:`esiac_sym.codegen.c_rewrite.pair_sincos`), so that the C compiler merges
        them into one ``sincos``.

    Returns
    -------
    source : str
        The C file (it includes ``<name>.h``, which must declare ``<name>_real``
        and ``<name>_int``).
    work : dict
        ``symbol -> {"sz_arg", "sz_res", "sz_iw", "sz_w"}`` as CasADi's header states.
    declarations : str
        CasADi's declarations of the entry points, in ``<name>_real``/``<name>_int`` types.

    Raises
    ------
    CodegenError
        If CasADi fails, its output is not in the expected form, a constant does
        not fit in ``float`` or the code calls a function that C99 lacks.
    """
    _check_real(real)
    opts = {"with_header": True, "prefix": name, "casadi_real": real, "casadi_int": CASADI_INT,
            "static_aux": True, "with_export": True, "verbose": True, "indent": 2}
    with tempfile.TemporaryDirectory(prefix="esiac_cg_") as tmp:
        try:
            cg = ca.CodeGenerator(f"{name}.c", opts)
            for f in functions:
                if pair_trig:
                    f = ca.Function(f.name(), f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out(),
                                    {"live_variables": False})
                cg.add(f)
            cg.generate(tmp + os.sep)
        except RuntimeError as exc:
            raise CodegenError(f"CasADi code generation failed: {exc}") from None
        with open(os.path.join(tmp, f"{name}.c"), encoding="utf-8") as fh:
            src = fh.read()
        with open(os.path.join(tmp, f"{name}.h"), encoding="utf-8") as fh:
            hdr = fh.read()
    if tmp in src or tmp in hdr:
        raise CodegenError("internal: CasADi's output names the temporary folder")
    real_block = _CASADI_REAL_BLOCK.format(real=real)
    for block in (real_block, _CASADI_INT_BLOCK):
        if src.count(block) != 1 or hdr.count(block) != 1:
            raise CodegenError(f"CasADi {ca.__version__}: unexpected form of its output (no '{block.splitlines()[1]}')")
    src = src.replace(real_block, f'#include "{name}.h"\n\n#define casadi_real {name}_real\n', 1)
    src = src.replace(_CASADI_INT_BLOCK, f"#define casadi_int {name}_int\n", 1)
    src = src.replace(" *   3) user code: owned by the user\n",
                      " *   3) user code: owned by the user\n"
                      f" * Post-processed by esiac_sym{' for single precision' if real == 'float' else ''}: "
                      "do not edit, regenerate.\n", 1)
    # CasADi's helpers expand to <name>_<id> (f0, s0, sign, ...), which could meet a public <name>_<role>
    # symbol; <name>_casadi_<id> cannot (no role starts with "casadi").
    prefix_line = f"  #define CASADI_PREFIX(ID) {name}_ ## ID\n"
    if src.count(prefix_line) != 1:
        raise CodegenError(f"CasADi {ca.__version__}: unexpected form of its output (no CASADI_PREFIX definition)")
    src = src.replace(prefix_line, f"  #define CASADI_PREFIX(ID) {name}_casadi_ ## ID\n")
    helpers = re.findall(r"^#define (casadi_\w+) CASADI_PREFIX\(", src, re.M)
    src = post.make_static(src, helpers)
    src = post.silence_unused_parameters(src)
    if pair_trig:
        src = post.pair_sincos(src)
    src = post.hoist_argument_checks(src, zeros=f"{name}_casadi_zeros")
    if real == "float":
        src = post.to_single(src)
        if pair_trig:  # one argument reduction per angle on every libm (see post.fuse_sincosf)
            src = post.fuse_sincosf(src, f"{name}_casadi_sincosf", f"#define casadi_int {name}_int\n")
    post.check_calls(src, ("casadi_", f"{name}_"))
    work: Dict[str, Dict[str, int]] = {}
    for sym, kind, value in _SZ.findall(hdr):
        work.setdefault(sym, {})["sz_" + kind.lower()] = int(value)
    for f in functions:
        if set(work.get(f.name(), {})) != {"sz_arg", "sz_res", "sz_iw", "sz_w"}:
            raise CodegenError(f"CasADi's header gives no work sizes for {f.name()}")
    start = hdr.index(_CASADI_INT_BLOCK) + len(_CASADI_INT_BLOCK)
    end = hdr.rindex("#ifdef __cplusplus")
    decls = hdr[start:end].strip("\n") + "\n"
    decls = re.sub(r"\bcasadi_real\b", f"{name}_real", decls)
    decls = re.sub(r"\bcasadi_int\b", f"{name}_int", decls)
    return src, work, decls


def _registers(src: str) -> Dict[int, int]:
    """Number of scalar locals (``a0, a1, ...``) of each ``casadi_f<i>``: their stack use."""
    out = {}
    for m in re.finditer(r"^static int casadi_f(\d+)\([^)]*\) \{\n((?:  casadi_real [^\n]*;\n)*)", src, re.M):
        out[int(m.group(1))] = sum(len(line.split(",")) for line in m.group(2).splitlines())
    return out


def _manifest_units(sysm) -> dict:
    """Units of the model (``""``: none stated) and the input limits (``"inf"``/``"-inf"``: JSON has no infinity)."""
    limits = None if sysm.input_limits is None else {
        "lower": [json_float(v) for v in sysm.input_limits[0]], "upper": [json_float(v) for v in sysm.input_limits[1]]}
    return {"state": list(sysm.state_units), "input": list(sysm.input_units), "output": list(sysm.output_units),
            "time": sysm.time_unit, "input_limits": limits}


def generate(result, real: str = "double", optimize: bool = True) -> Dict[str, str]:
    """C code, header, build files, example, manifest and README for ``generated/<name>/``.

    Parameters
    ----------
    result : DesignResult
        The output of :func:`esiac_sym.design`.
    real : {"double", "float"}
        Scalar type of the generated code. ``"float"`` rewrites literals and
        math calls to single precision (see :mod:`esiac_sym.codegen.c_rewrite`).
    optimize : bool
        Simplify the trigonometric terms and merge common subexpressions
        first (see :func:`c_functions`). The results then agree with the
        design's CasADi evaluation to rounding (well within 1e-12 relative,
        1e-12 absolute near zero), no longer bit for bit.

    Returns
    -------
    dict of str to str
        Relative file name -> content, deterministic byte for byte (no
        timestamps, no absolute paths). Write it with
        :func:`esiac_sym.artifacts.write_folder`; ``design.json`` is not included.

    Raises
    ------
    CodegenError
        On an invalid ``real`` or any failure of code generation.

    Examples
    --------
    >>> files = generate(es.design(mf.system, mf.design))          # doctest: +SKIP
    >>> write_folder("generated/" + mf.system.name, files)         # doctest: +SKIP
    """
    _check_real(real)
    name = result.system.name
    funcs = c_functions(result, optimize)
    layout = cruntime.runtime_layout(result)
    src, work, decls = generate_source(name, [g.function for g in funcs], real, pair_trig=optimize)
    # scalar locals a function needs with register reuse (CasADi's live variables): its stack estimate; the
    # code itself may be generated without reuse (pair_trig), which the C compiler's allocation undoes
    regs = {i: int(g.function.sz_w()) for i, g in enumerate(funcs)} if optimize else _registers(src)
    src += cfiles.wrappers(name, funcs)
    ctx = cfiles.Context(name=name, real=real, funcs=funcs, work=work, registers=regs,
                         tool_version=__version__, casadi_version=ca.__version__, result=result,
                         uses_sign="casadi_sign(" in src, runtime=layout)
    manifest = {
        "model": name,
        "relative_degree": [int(r) for r in result.linearization.relative_degree],
        "units": _manifest_units(result.system),
        "gains": result.gains.to_dict(),
        "P": [[float(v) for v in row] for row in result.certificate.P.tolist()],
        "real": real,
        "int": CASADI_INT,
        "header": f"{name}.h",
        "sources": [f"{name}.c"] + ([f"{name}_esiac.c"] if layout is not None else []),
        "functions": {g.symbol: g.manifest_entry(work[g.symbol]) for g in funcs},
        "runtime": cruntime.runtime_manifest(name, layout, real),
        "generator": {"esiac_sym": __version__, "casadi": ca.__version__},
    }
    files = {
        f"{name}.c": src,
        f"{name}.h": cfiles.header(ctx, decls),
        f"example_{name}.c": cfiles.example(ctx),
        "Makefile": cfiles.makefile(ctx),
        "CMakeLists.txt": cfiles.cmake(ctx),
        "manifest.json": dumps_json(manifest),
        "README.md": cfiles.readme(ctx),
    }
    if layout is not None:
        files.update(cruntime.runtime_files(ctx, layout))
    _log.info("generated C for %s (%s): %s", name, real, ", ".join(g.symbol for g in funcs))
    return files
