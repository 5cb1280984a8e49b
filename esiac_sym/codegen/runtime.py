"""Codegen stage: the embedded runtime, the whole adaptive loop in one C context.

:func:`runtime_files` writes ``<name>_esiac.h`` and ``<name>_esiac.c`` beside
the generated functions (:mod:`esiac_sym.codegen.generate`); they call the
functions' ``<symbol>_eval`` wrappers and nothing else (no heap, no globals,
no I/O). One :c:type:`<name>_esiac_ctx` per controlled system, of fixed size.
A program calls ``<name>_esiac_step`` once per sample period ``T_s``:

1. the reference ``yd`` at ``t`` (``<name>_reference``; or the caller's ``yd``);
2. ``u = <name>_controller(x, yd, delta_hat)`` with the cycle's estimate, then
   saturated to ``[u_min, u_max]`` and rate-limited to ``|u - u_prev| <=
   du_max T_s`` (``u_prev``: the last finite ``u`` computed; none after
   ``init``/``reset``; it carries over a cycle boundary, so a task that
   resets the plant between cycles sees ``u`` ramp from the previous cycle's
   last value), both off by default (infinite bounds) except that
   ``u_min``/``u_max`` default to the model's ``input_limits``;
3. the cost integrand ``F_j = <name>_cost_integrand(x, yd)`` is accumulated
   (compensated summation);
4. at the cycle's last sample ``j = N - 1`` (``N = t_f / T_s``) the cycle cost
   is complete: the trapezoid rule over the ``N`` samples of the cycle, the
   last interval ``[(N - 1) T_s, t_f]`` taken at its start value (no sample of
   the next cycle is needed, so an iterative task that resets the plant
   between cycles and a continuous one drive the runtime alike; second order
   in ``T_s`` overall), ``J = T_s (sum_j F_j - F_0 / 2 + F_(N-1) / 2)``; then
   the MES update ``<name>_mes_update(k, J, state, p)`` runs once (``k``: the
   number of updates done so far) and its estimate is used from the next
   sample on.

Sample ``j`` of cycle ``k`` is the ``(k N + j + 1)``-th call; ``t`` is only
passed to the reference (the design's reference restarts each cycle: pass
the time in the cycle, ``j T_s``).

Faults (negative status): a non-finite ``t``, ``x`` or ``yd`` never reaches
``u`` or the estimator: ``u`` is the last finite ``u`` computed (zero before
any, or always zero with ``fault_output_zero``), the sample's ``F`` is not
accumulated and the cycle is marked faulty: at its end ``J`` is NaN, the update
is skipped and the estimator keeps its state (``E_COST``). A non-finite ``u``
from the controller with finite inputs (outside the model's domain) is
``E_CONTROL`` (the same fallback, the cost still accumulated); a non-finite
cycle cost is ``E_COST``; a non-finite MES result is ``E_ESTIMATE`` (the
estimator keeps its last finite state). The first fault met in a step is
returned; a cycle ends on schedule whatever happens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import CodegenError
from ..synthesis.estimator.mes import ParametricStep, parametric_step
from .c_literals import c_number
from .folder_files import Context
from .render import render

__all__ = ["STATUS", "CODES", "CONFIG_REALS", "config_assignments", "cycle_cost", "RuntimeLayout", "PyRuntime",
           "default_config", "runtime_layout", "runtime_files", "runtime_manifest"]

#: Status codes of ``<name>_esiac_step`` / ``_init``: (name, value, meaning).
STATUS = (
    ("OK", 0, "sample done"),
    ("UPDATED", 1, "sample done; it ended a cycle and the MES update ran: a new delta_hat from the next sample"),
    ("HELD", 2, "sample done; it ended a cycle with learning held (hold): J computed, the estimator unchanged"),
    ("E_ARG", -1, "a NULL pointer (ctx, x, u; cfg in init; yd when the reference is given at run time), or a ctx "
                  "that init did not make (memory never initialized, or overwritten): nothing done"),
    ("E_CONFIG", -2, "init: a configuration entry is not finite or out of range, or T_s does not divide t_f; "
                     "the context is unusable until a successful init"),
    ("E_TIME", -3, "t is not finite: u is the fallback, the sample's cost is lost (the cycle is faulty)"),
    ("E_STATE", -4, "x has a NaN or Inf: u is the fallback, the sample's cost is lost (the cycle is faulty)"),
    ("E_REFERENCE", -5, "yd (given or evaluated) has a NaN or Inf: as E_STATE"),
    ("E_CONTROL", -6, "the controller gave a non-finite u for finite inputs (outside its domain): u is the "
                      "fallback; the cost is accumulated"),
    ("E_COST", -7, "the cycle ended with a faulty sample or a non-finite J: J is NaN or that value, the MES "
                   "update skipped, the estimator keeps its state"),
    ("E_ESTIMATE", -8, "the MES update gave a non-finite state or estimate: the estimator keeps its last finite state"),
)
#: Status name -> value.
CODES = {nm: v for nm, v, _ in STATUS}
#: The real entries of ``<name>_esiac_config`` in struct order, each with the :class:`RuntimeLayout` size
#: that is its length (None: one); two ``uint32_t`` follow (``fault_output_zero``, ``reserved``).
CONFIG_REALS = (("T_s", None), ("mes", "nparam"), ("mes_state0", "nmes"), ("delta0", "ndelta"),
                ("delta_lo", "ndelta"), ("delta_hi", "ndelta"), ("u_min", "nu"), ("u_max", "nu"), ("du_max", "nu"))
_MAX_SAMPLES = 2 ** 24  # counters and sample indices stay exact in float


def cycle_cost(total: float, first: float, last: float, T_s: float) -> float:
    """``J`` of a cycle from the sum of its samples' cost integrand and the first and last of them.

    The trapezoid rule over the cycle's samples, the last interval ``[(N - 1) T_s, t_f]`` at its start value:
    ``J = T_s (sum F_j - F_0 / 2 + F_(N-1) / 2)`` (what the generated runtime computes).
    """
    return T_s * (total - 0.5 * first + 0.5 * last)


@dataclass(frozen=True)
class RuntimeLayout:
    """Sizes and defaults of a design's runtime (all read from the design)."""

    nx: int
    nyd: int
    nu: int
    ndelta: int
    nmes: int
    mes_layout: Tuple[Tuple[str, int], ...]
    mes_values: Tuple[float, ...]
    mes_state0: Tuple[float, ...]
    delta0: Tuple[float, ...]
    lo: Tuple[float, ...]
    hi: Tuple[float, ...]
    u_min: Tuple[float, ...]
    u_max: Tuple[float, ...]
    T_s: float
    samples: int
    t_f: float
    symbolic_reference: bool
    variant: str
    step: ParametricStep

    @property
    def nparam(self) -> int:
        return len(self.mes_values)

    def config_reals(self) -> int:
        return sum(1 if size is None else getattr(self, size) for _, size in CONFIG_REALS)

    def context_reals(self) -> int:
        return self.config_reals() + self.nparam + 2 * self.ndelta + self.nmes + self.ndelta + self.nu + 5

    def context_bytes(self, real: str) -> int:
        """``sizeof(<name>_esiac_ctx)``: the reals, then ``uint32_t`` in even counts (no padding on any usual ABI)."""
        return self.context_reals() * (4 if real == "float" else 8) + 4 * (_CFG_INTS + _CTX_INTS)

    def config_bytes(self, real: str) -> int:
        return self.config_reals() * (4 if real == "float" else 8) + 4 * _CFG_INTS


_CFG_INTS = 2   # fault_output_zero, reserved
_CTX_INTS = 8   # samples, sample, cycles, updates, held, have_u, faulty, ready


def runtime_layout(result) -> Optional[RuntimeLayout]:
    """The runtime's layout, or None when the design has no discrete MES (nothing to run per cycle).

    Raises
    ------
    CodegenError
        More than 2^24 samples per cycle (the counters must stay exact in float).
    """
    mes = result.mes
    if mes is None or mes.kind != "discrete" or mes.step is None:
        return None
    sysm = result.system
    ps = parametric_step(mes)
    n = mes.n_params
    if result.samples_per_cycle > _MAX_SAMPLES:
        raise CodegenError(f"{result.samples_per_cycle} samples per cycle (t_f / T_s): the runtime counts up to "
                           f"{_MAX_SAMPLES}")
    if sysm.input_limits is None:
        u_min, u_max = (-math.inf,) * sysm.p, (math.inf,) * sysm.p
    else:
        u_min, u_max = tuple(sysm.input_limits[0]), tuple(sysm.input_limits[1])
    return RuntimeLayout(
        nx=sysm.n, nyd=result.reference.size, nu=sysm.p, ndelta=n, nmes=len(mes.initial_state),
        mes_layout=ps.layout[:-2], mes_values=ps.values[:-2 * n],
        mes_state0=tuple(mes.initial_state), delta0=tuple(mes.initial_delta_hat),
        lo=ps.values[-2 * n:-n], hi=ps.values[-n:], u_min=u_min, u_max=u_max,
        T_s=result.sample_period, samples=result.samples_per_cycle, t_f=float(result.cost.t_f),
        symbolic_reference=result.reference.generator is not None, variant=mes.variant, step=ps)


def _param_doc(lay: RuntimeLayout) -> str:
    parts, off = [], 0
    for name, size in lay.mes_layout:
        parts.append(f"{name} [{off}..{off + size - 1}]" if size > 1 else f"{name} [{off}]")
        off += size
    return ", ".join(parts)


def runtime_manifest(name: str, lay: Optional[RuntimeLayout], real: str) -> dict:
    """The ``runtime`` entry of ``manifest.json``."""
    if lay is None:
        return {"available": False,
                "reason": "the design has no discrete MES (a continuous law, or none): the runtime runs the MES "
                          "update once per cycle"}
    p = f"{name}_esiac_"
    off, blocks = 0, []
    for nm, size in lay.mes_layout:
        blocks.append({"name": nm, "offset": off, "size": size})
        off += size
    return {
        "available": True,
        "header": f"{name}_esiac.h",
        "sources": [f"{name}_esiac.c"],
        "context": f"{p}ctx",
        "config": f"{p}config",
        "context_bytes": lay.context_bytes(real),
        "config_bytes": lay.config_bytes(real),
        "functions": {k: p + k for k in ("config_default", "init", "step", "reset", "hold", "delta_hat",
                                         "last_cost", "cycles", "status_name")},
        "step_signature": f"int {p}step({p}ctx* ctx, {name}_real t, const {name}_real* x, const {name}_real* yd, "
                          f"{name}_real* u)",
        "T_s": lay.T_s,
        "t_f": lay.t_f,
        "samples_per_cycle": lay.samples,
        "yd_optional": lay.symbolic_reference,
        "sizes": {"x": lay.nx, "yd": lay.nyd, "u": lay.nu, "delta_hat": lay.ndelta, "mes_state": lay.nmes,
                  "mes": lay.nparam},
        "mes_variant": lay.variant,
        "mes_layout": blocks,
        "cost_quadrature": "trapezoid over the cycle's samples, the last interval at its start value: "
                           "J = T_s (sum F_j - F_0 / 2 + F_(N-1) / 2)",
        "mes_update": "at the cycle's last sample j = N - 1, once per cycle",
        "status": {nm: {"value": v, "meaning": m} for nm, v, m in STATUS},
    }


def runtime_files(ctx: Context, lay: RuntimeLayout) -> Dict[str, str]:
    """``<name>_esiac.h`` and ``<name>_esiac.c`` for ``ctx``'s design."""
    return {f"{ctx.name}_esiac.h": _header(ctx, lay), f"{ctx.name}_esiac.c": _source(ctx, lay)}


def _header(ctx: Context, lay: RuntimeLayout) -> str:
    n, rt = ctx.name, ctx.rt
    N = n.upper()
    p = f"{n}_esiac_"
    g = f"{N}_ESIAC_H"
    status = "\n".join(f"#define {N}_ESIAC_{nm} {v} /* {m} */" for nm, v, m in STATUS)
    lines = render("runtime.h", n=n, ctx_tool_version=ctx.tool_version, p=p, lay_T_s_g=format(lay.T_s, 'g'),
                   lay_t_f_g=format(lay.t_f, 'g'), lay_samples=lay.samples, lay_variant=lay.variant, g=g, N=N,
                   lay_nx=lay.nx, lay_nyd=lay.nyd, lay_nu=lay.nu, lay_ndelta=lay.ndelta, lay_nmes=lay.nmes,
                   lay_nparam=lay.nparam, T_F=c_number(lay.t_f, ctx.real),
                   context_bytes=lay.context_bytes(ctx.real), status=status, rt=rt, param_doc=_param_doc(lay),
                   yd_doc=("or NULL (the generated reference at t)" if lay.symbolic_reference else
                           "(required: the reference is given at run time)"))
    return lines


def _source(ctx: Context, lay: RuntimeLayout) -> str:
    n, rt, real = ctx.name, ctx.rt, ctx.real
    N = n.upper()
    p = f"{n}_esiac_"
    E = f"{N}_ESIAC_"
    zero, half = c_number(0.0, real), c_number(0.5, real)

    defaults = config_assignments(default_config(lay), "  cfg->", real, rt)
    defaults += ["  cfg->fault_output_zero = 0;", "  cfg->reserved = 0;"]
    ranges = _ranges(lay, E)
    # the reference, the controller and the cost in one generated call, or the reference given at run time
    core_call = render("runtime_core_symbolic.c" if lay.symbolic_reference else "runtime_core_given.c", n=n, p=p,
                       E=E).rstrip("\n")
    status_cases = "\n".join(f"    case {E}{nm}: return \"{nm}\";" for nm, _, _ in STATUS)
    src = render("runtime.c", n=n, ctx_tool_version=ctx.tool_version, p=p, E=E, rt=rt,
                 config_defaults="\n".join(defaults), zero=zero, T_F=c_number(lay.t_f, real),
                 ratio_min=c_number(0.5, real), MAX_SAMPLES=c_number(float(2 ** 24), real), half=half,
                 fabs_suffix="f" if real == "float" else "",
                 period_rtol=c_number(1e-6 if real == "float" else 1e-9, real), ranges=ranges,
                 status_cases=status_cases, yd_buffers=f"ydbuf[{E}NYD], tt[1], " if lay.symbolic_reference else "",
                 core_call=core_call)
    return src


def _ranges(lay: RuntimeLayout, E: str) -> str:
    """C checks of the MES constants' ranges at init (the spec's own checks: positive, filters in range)."""
    out, off = [], 0
    rules = {"h": ("> 0", "< 2"), "l": ("> 0", "<= 1"), "r": ("> 0", "< 1")}
    for name, size in lay.mes_layout:
        lo, hi = rules.get(name, ("> 0", None))
        for i in range(size):
            cond = f"cfg->mes[{off + i}] {lo}" + (f" && cfg->mes[{off + i}] {hi}" if hi else "")
            out.append(f"  if (!({cond})) return {E}E_CONFIG; /* {name}{'_' + str(i + 1) if size > 1 else ''} */")
        off += size
    return "\n".join(out)


def config_assignments(cfg: Dict[str, object], prefix: str, real: str, ctype: str,
                       fields=CONFIG_REALS) -> List[str]:
    """The C statements that set a runtime configuration's real entries: ``<prefix><field>[i] = <literal>;``.

    In struct order (``fields``, :data:`CONFIG_REALS`); a scalar field (size None) is ``<prefix><field> =``. The
    one writer of the configuration's values: the runtime's ``config_default`` and the FMU's defaults.
    """
    out = []
    for field, size in fields:
        values = cfg[field]
        if size is None:
            v = values[0] if isinstance(values, (list, tuple)) else values
            out.append(f"{prefix}{field} = {c_number(v, real, ctype)};")
        else:
            out += [f"{prefix}{field}[{i}] = {c_number(v, real, ctype)};" for i, v in enumerate(values)]
    return out


def default_config(lay: RuntimeLayout) -> Dict[str, object]:
    """``<name>_esiac_config_default`` in Python: field -> value (tuples for the arrays)."""
    return {"T_s": lay.T_s, "mes": lay.mes_values, "mes_state0": lay.mes_state0, "delta0": lay.delta0,
            "delta_lo": lay.lo, "delta_hi": lay.hi, "u_min": lay.u_min, "u_max": lay.u_max,
            "du_max": (math.inf,) * lay.nu, "fault_output_zero": 0}


class PyRuntime:
    """The runtime's semantics in Python, on the design's own CasADi functions (the reference for tests).

    ``step(t, x, yd=None) -> (status, u)`` does what ``<name>_esiac_step`` does (see the module
    docstring), in double precision; ``delta_hat``, ``last_cost``, ``cycles`` as the accessors.
    ``config``: entries of :func:`default_config` to change.
    """

    def __init__(self, result, config: Optional[Dict[str, object]] = None):
        lay = runtime_layout(result)
        if lay is None:
            raise CodegenError("the design has no discrete MES: no runtime")
        self.lay = lay
        cfg = default_config(lay)
        for key, value in (config or {}).items():
            if key not in cfg:
                raise CodegenError(f"runtime configuration has no entry {key!r} (entries: {', '.join(cfg)})")
            cfg[key] = value
        self.cfg = {k: (np.asarray(v, dtype=float) if isinstance(v, (tuple, list, np.ndarray)) else v)
                    for k, v in cfg.items()}
        ratio = lay.t_f / float(self.cfg["T_s"])
        self.samples = int(round(ratio))
        if self.samples < 1 or abs(ratio - self.samples) > 1e-9 * ratio:
            raise CodegenError(f"runtime T_s = {self.cfg['T_s']} does not divide t_f = {lay.t_f}")
        self.p = np.concatenate([self.cfg["mes"], self.cfg["delta_lo"], self.cfg["delta_hi"]])
        self._ctrl = result.controller.controller
        self._ref = result.reference.generator
        self._cost = result.cost_integrand
        self._upd = lay.step.function
        self.held = False
        self.reset()

    def reset(self) -> None:
        c = self.cfg
        self.state = np.array(c["mes_state0"], dtype=float)
        self.delta_hat = np.clip(np.asarray(c["delta0"], dtype=float), c["delta_lo"], c["delta_hi"])
        self.u_prev = np.zeros(self.lay.nu)
        self.have_u = False
        self.J_sum, self.F_first, self.last_cost = 0.0, 0.0, math.nan
        self.sample = self.cycles = self.updates = 0
        self.faulty = False

    def hold(self, on: bool) -> None:
        self.held = bool(on)

    def _fallback(self) -> np.ndarray:
        if self.have_u and not self.cfg["fault_output_zero"]:
            return self.u_prev.copy()
        return np.zeros(self.lay.nu)

    def step(self, t: float, x, yd=None) -> Tuple[int, np.ndarray]:
        codes = CODES
        x = np.asarray(x, dtype=float)
        status, F = codes["OK"], 0.0
        if not math.isfinite(t):
            status = codes["E_TIME"]
        elif not np.all(np.isfinite(x)):
            status = codes["E_STATE"]
        elif yd is None:
            if self._ref is None:
                return codes["E_ARG"], np.zeros(self.lay.nu)
            yd = np.asarray(self._ref(t), dtype=float).ravel()
        if status == codes["OK"] and not np.all(np.isfinite(np.asarray(yd, dtype=float))):
            status = codes["E_REFERENCE"]
        if status != codes["OK"]:
            u = self._fallback()
            self.faulty = True
        else:
            yd = np.asarray(yd, dtype=float)
            uc = np.asarray(self._ctrl(x, yd, self.delta_hat), dtype=float).ravel()
            if not np.all(np.isfinite(uc)):
                status, u = codes["E_CONTROL"], self._fallback()
            else:
                c = self.cfg
                v = np.minimum(np.maximum(uc, c["u_min"]), c["u_max"])
                if self.have_u:
                    step = c["du_max"] * c["T_s"]
                    v = np.minimum(np.maximum(v, self.u_prev - step), self.u_prev + step)
                u, self.u_prev, self.have_u = v.copy(), v.copy(), True
            F = float(self._cost(x, yd))
            if not math.isfinite(F):
                self.faulty, F = True, 0.0
            else:
                self.J_sum += F
                if self.sample == 0:
                    self.F_first = F
        self.sample += 1
        if self.sample == self.samples:
            s = self._end_cycle(F, codes)
            if status == codes["OK"]:
                status = s
        return status, u

    def _end_cycle(self, F_last: float, codes) -> int:
        J = cycle_cost(self.J_sum, self.F_first, F_last, float(self.cfg["T_s"]))
        self.cycles += 1
        self.sample, self.J_sum = 0, 0.0
        if self.faulty or not math.isfinite(J):
            self.last_cost = math.nan if self.faulty else J
            self.faulty = False
            return codes["E_COST"]
        self.last_cost = J
        if self.held:
            return codes["HELD"]
        s_next, d_next = (np.asarray(v, dtype=float).ravel() for v in
                          self._upd(float(self.updates), J, self.state, self.p))
        if not (np.all(np.isfinite(s_next)) and np.all(np.isfinite(d_next))):
            return codes["E_ESTIMATE"]
        self.state, self.delta_hat = s_next, d_next
        self.updates += 1
        return codes["UPDATED"]
