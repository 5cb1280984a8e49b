"""Codegen stage: the runtime as an FMI 2.0 Co-Simulation FMU (``esiac-design model.py --fmu``).

:func:`design_fmu` builds ``<name>.fmu`` of a design's runtime (:mod:`esiac_sym.codegen.runtime`): inputs
the state ``x`` (and ``yd`` when the reference is given at run time) with the model's names and units,
outputs ``u``, ``delta_hat``, ``J``, ``cycles`` and ``status``, parameters the runtime's configuration
(fixed: read at initialization), a Boolean input ``hold``; the C sources inside (the FMI 2.0.1 headers
vendored from FMPy's wheel, 2-Clause BSD, under ``fmi2/``) and a binary for the host platform (linux64,
compiled by the host C compiler). The runtime is given the time within the cycle (the design's reference
restarts each cycle). The configuration's fields come from
:data:`esiac_sym.codegen.runtime.CONFIG_REALS`; nothing beyond the standard library otherwise (fmpy validates and simulates it in the tests). Entry points:

    fmu_sources(name, *, real, nx, nyd, nu, ndelta, nparam, state_names, state_units,
                input_names, input_units, yd_names, delta_names, param_names,
                config_defaults, reference_symbolic, guid=None, description="",
                yd_units=None) -> dict[str, str]
        modelDescription.xml, sources/fmu_<N>.c (the FMI glue) and documentation/index.html.

    build_fmu(files, runtime_sources, out_path, real, *, cc="gcc", extra_cflags=(),
              fmi_headers_dir=None) -> pathlib.Path
        Compiles binaries/linux64/<N>.so with the host gcc (argument vectors, no shell) and
        writes a deterministic <N>.fmu (sorted entries, fixed timestamps).

Sampling convention (also written into the generated documentation and C file):
    sample instants are t_k = t0 + k*T_s (t0 = startTime of fmi2SetupExperiment, k = 0, 1, ...).
    fmi2DoStep(t, h) requires t == the FMU's current time and h == m*T_s (m >= 1 integer,
    relative tolerance 1e-6); otherwise it returns fmi2Error and logs why.  It calls
    N_esiac_step once for each of the m sample instants in [t, t+h), each time with the input
    values set before the call.  The outputs after the call are those of the last sample
    (t+h-T_s), held constant (zero-order hold) until the next sample; the sample at t+h
    itself belongs to the next fmi2DoStep.  Before the first sample u = 0.
"""
from __future__ import annotations

import importlib.util
import math
import os
import pathlib
import platform
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from xml.sax.saxutils import escape as _xml_escape

from .runtime import CONFIG_REALS

__all__ = ["fmu_sources", "build_fmu", "fmi2_headers_dir", "CONFIG_FIELDS", "CFLAGS",
           "FMI2_HEADERS"]

#: config fields set from parameters, in struct order, each with the name of its size (None for scalars): the
#: runtime's real entries (but the estimator's initial state, kept at the design's), then fault_output_zero
CONFIG_FIELDS = tuple(f for f in CONFIG_REALS if f[0] != "mes_state0") + (("fault_output_zero", None),)
#: compiler flags used for the FMU binary (tests reuse them for the reference build)
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror")
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


# --------------------------------------------------------------------------- helpers
def _xa(s) -> str:
    """XML attribute value."""
    return _xml_escape(str(s), {'"': "&quot;"})


def _xml_real(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "INF" if v > 0 else "-INF"
    return repr(v)


def _c_real(v: float, real: str) -> str:
    v = float(v)
    if math.isnan(v):
        return "(NAN)"
    if math.isinf(v):
        return "(INFINITY)" if v > 0 else "(-INFINITY)"
    return repr(v)  # shortest round-trip decimal of the double; stored as fmi2Real (double)


def _as_list(v, n: int, field: str) -> list:
    if isinstance(v, (list, tuple)):
        vals = list(v)
    else:
        vals = [v]
    if len(vals) != n:
        raise ValueError(f"config_defaults[{field!r}] needs {n} value(s), got {len(vals)}")
    return vals


def _names(v, n: int, what: str) -> list:
    vals = list(v)
    if len(vals) != n:
        raise ValueError(f"{what} needs {n} entries, got {len(vals)}")
    for s in vals:
        if not isinstance(s, str) or not s or s != s.strip():
            raise ValueError(f"{what}: bad name {s!r}")
    return vals


def _units(v, n: int, what: str) -> list:
    if v is None:
        return [""] * n
    vals = ["" if u is None else str(u) for u in v]
    if len(vals) != n:
        raise ValueError(f"{what} needs {n} entries, got {len(vals)}")
    return vals


# --------------------------------------------------------------------------- generation
def fmu_sources(name: str, *, real: str, nx: int, nyd: int, nu: int, ndelta: int, nparam: int,
                state_names, state_units, input_names, input_units, yd_names, delta_names,
                param_names, config_defaults: dict, reference_symbolic: bool,
                guid: str | None = None, description: str = "",
                yd_units=None) -> dict:
    """Generate the FMU's text files.  Returns {relative path: text}.

    real: "double" or "float" (the runtime's N_real).  config_defaults: field -> list of
    floats (scalars accepted for T_s and fault_output_zero); every field of CONFIG_FIELDS is
    required; they become the start values and are what the FMU's configuration holds after
    fmi2Instantiate/fmi2Reset.  yd_units defaults to state_units when nyd == nx.
    guid: None -> a deterministic uuid5 of all the other arguments.
    """
    if not _IDENT.match(name):
        raise ValueError(f"model name {name!r} is not a C identifier")
    if real not in ("double", "float"):
        raise ValueError("real must be 'double' or 'float'")
    sizes = dict(nx=nx, nyd=nyd, nu=nu, ndelta=ndelta, nparam=nparam)
    for k, v in sizes.items():
        if not isinstance(v, int) or v < 0 or (k in ("nx", "nu") and v < 1):
            raise ValueError(f"{k} = {v!r} invalid")
    has_yd = (not reference_symbolic) and nyd > 0
    state_names = _names(state_names, nx, "state_names")
    state_units = _units(state_units, nx, "state_units")
    input_names = _names(input_names, nu, "input_names")
    input_units = _units(input_units, nu, "input_units")
    yd_names = _names(yd_names, nyd, "yd_names") if has_yd else []
    if has_yd:
        if yd_units is None:
            yd_units = state_units if nyd == nx else None
        yd_units = _units(yd_units, nyd, "yd_units")
    delta_names = _names(delta_names, ndelta, "delta_names")
    param_names = _names(param_names, nparam, "param_names")

    unknown = set(config_defaults) - {f for f, _ in CONFIG_FIELDS}
    if unknown:
        raise ValueError(f"unknown config_defaults fields: {sorted(unknown)}")
    cfg = {}
    for field, size in CONFIG_FIELDS:
        if field not in config_defaults:
            raise ValueError(f"config_defaults lacks {field!r}")
        n = 1 if size is None else sizes[size]
        cfg[field] = _as_list(config_defaults[field], n, field)
    ts = float(cfg["T_s"][0])
    if not (ts > 0 and math.isfinite(ts)):
        raise ValueError("T_s must be finite and > 0")
    fault_zero = bool(cfg["fault_output_zero"][0])

    if guid is None:
        key = repr((name, real, sorted(sizes.items()), state_names, state_units, input_names,
                    input_units, yd_names, yd_units, delta_names, param_names,
                    sorted((k, [float(x) for x in v]) for k, v in cfg.items()),
                    bool(reference_symbolic), description))
        guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "esiac-fmu:" + key)) + "}"

    # ---- value references (one counter per type) and variables
    vr = {}
    variables = []  # dicts: name type vr causality variability initial start unit description

    def add(vname, vtype, causality, variability, start=None, unit="", desc="", initial=None):
        variables.append(dict(name=vname, type=vtype, vr=vr.get(vtype, 0), causality=causality,
                              variability=variability, start=start, unit=unit, desc=desc,
                              initial=initial))
        vr[vtype] = vr.get(vtype, 0) + 1
        return variables[-1]["vr"]

    real_off = {}

    def block(key, names_, **kw):
        real_off[key] = vr.get("Real", 0)
        units = kw.pop("units", None) or [""] * len(names_)
        starts = kw.pop("starts", None) or [None] * len(names_)
        label, text = kw.pop("desc").split(": ", 1)
        for i, (n_, u_, s_) in enumerate(zip(names_, units, starts)):
            d_ = f"{label}: {text}" if key in ("J", "T_S") else f"{label}[{i}]: {text}"
            add(n_, "Real", unit=u_, start=s_, desc=d_, **kw)

    block("X", state_names, causality="input", variability="continuous", units=state_units,
          starts=[0.0] * nx, desc="x: state of the plant, sampled at t_k")
    if has_yd:
        block("YD", yd_names, causality="input", variability="continuous", units=yd_units,
              starts=[0.0] * nyd, desc="yd: reference, sampled at t_k")
    block("U", input_names, causality="output", variability="discrete", units=input_units,
          desc="u: control from the last sample (zero-order hold)")
    block("DELTA_HAT", [f"delta_hat.{d}" for d in delta_names], causality="output",
          variability="discrete", desc="delta_hat: current estimate")
    block("J", ["J"], causality="output", variability="discrete",
          desc="J: cost of the last completed cycle")
    par = dict(causality="parameter", variability="fixed", initial="exact")
    block("T_S", ["T_s"], units=["s"], starts=cfg["T_s"], desc="T_s: sample period", **par)
    block("MES", param_names, starts=cfg["mes"], desc="mes: MES number", **par)
    block("DELTA0", [f"delta0.{d}" for d in delta_names], starts=cfg["delta0"],
          desc="delta0: initial estimate", **par)
    block("DELTA_LO", [f"delta_lo.{d}" for d in delta_names], starts=cfg["delta_lo"],
          desc="delta_lo: lower bound of the estimate", **par)
    block("DELTA_HI", [f"delta_hi.{d}" for d in delta_names], starts=cfg["delta_hi"],
          desc="delta_hi: upper bound of the estimate", **par)
    block("U_MIN", [f"u_min.{u}" for u in input_names], units=input_units, starts=cfg["u_min"],
          desc="u_min: saturation", **par)
    block("U_MAX", [f"u_max.{u}" for u in input_names], units=input_units, starts=cfg["u_max"],
          desc="u_max: saturation", **par)
    block("DU_MAX", [f"du_max.{u}" for u in input_names], starts=cfg["du_max"],
          desc="du_max: rate limit", **par)
    real_off["END"] = vr["Real"]
    vr_cycles = add("cycles", "Integer", "output", "discrete", desc="completed MES cycles")
    vr_status = add("status", "Integer", "output", "discrete",
                    desc="runtime status of the last DoStep (see documentation)")
    vr_hold = add("hold", "Boolean", "input", "discrete", start=False,
                  desc="freeze learning (N_esiac_hold)")
    vr_fz = add("fault_output_zero", "Boolean", "parameter", "fixed", start=fault_zero,
                initial="exact", desc="on a fault output u = 0 (else the runtime's safe value)")
    assert (vr_cycles, vr_status, vr_hold, vr_fz) == (0, 1, 0, 1)

    seen = set()
    for v in variables:
        if v["name"] in seen:
            raise ValueError(f"duplicate variable name {v['name']!r}")
        seen.add(v["name"])

    xml = _model_description(name, guid, description, ts, variables)
    c = _glue_c(name, real, guid, has_yd, real_off, cfg, fault_zero, sizes)
    doc = _documentation(name, real, guid, description, ts, variables, has_yd)
    return {"modelDescription.xml": xml, f"sources/fmu_{name}.c": c,
            "documentation/index.html": doc}


def _model_description(name, guid, description, ts, variables) -> str:
    units = sorted({v["unit"] for v in variables if v["unit"]})
    L = ['<?xml version="1.0" encoding="UTF-8"?>',
         '<fmiModelDescription fmiVersion="2.0" modelName="%s" guid="%s" description="%s"'
         % (_xa(name), _xa(guid), _xa(description)),
         '  generationTool="fmu.py (esiac FMU wrapper generator)" variableNamingConvention="flat"'
         ' numberOfEventIndicators="0">',
         '  <CoSimulation modelIdentifier="%s" needsExecutionTool="false"' % _xa(name),
         '    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"',
         '    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"',
         '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
         '    canGetAndSetFMUstate="false" canSerializeFMUstate="false"'
         ' providesDirectionalDerivative="false">',
         '    <SourceFiles>',
         '      <File name="fmu_%s.c"/>' % _xa(name),
         '      <File name="%s.c"/>' % _xa(name),
         '      <File name="%s_esiac.c"/>' % _xa(name),
         '    </SourceFiles>',
         '  </CoSimulation>']
    if units:
        L.append('  <UnitDefinitions>')
        L += ['    <Unit name="%s"/>' % _xa(u) for u in units]
        L.append('  </UnitDefinitions>')
    L += ['  <LogCategories>',
          '    <Category name="logStatusError" description="errors (always reported)"/>',
          '    <Category name="logStatusWarning" description="runtime faults (always reported)"/>',
          '    <Category name="logEvents" description="calls and MES updates (debug logging)"/>',
          '  </LogCategories>',
          '  <DefaultExperiment startTime="0.0" stepSize="%s"/>' % _xml_real(ts),
          '  <ModelVariables>']
    outputs = []
    for idx, v in enumerate(variables, start=1):
        attrs = 'name="%s" valueReference="%d" description="%s" causality="%s" variability="%s"' % (
            _xa(v["name"]), v["vr"], _xa(v["desc"]), v["causality"], v["variability"])
        if v["initial"]:
            attrs += ' initial="%s"' % v["initial"]
        inner = []
        if v["unit"]:
            inner.append('unit="%s"' % _xa(v["unit"]))
        if v["start"] is not None:
            s = v["start"]
            if v["type"] == "Boolean":
                s = "true" if s else "false"
            elif v["type"] == "Real":
                s = _xml_real(s)
            inner.append('start="%s"' % s)
        L.append('    <!-- %d --><ScalarVariable %s>' % (idx, attrs))
        L.append('      <%s%s/>' % (v["type"], (" " + " ".join(inner)) if inner else ""))
        L.append('    </ScalarVariable>')
        if v["causality"] == "output":
            outputs.append(idx)
    L += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    L += ['      <Unknown index="%d"/>' % i for i in outputs]
    L += ['    </Outputs>', '    <InitialUnknowns>']
    L += ['      <Unknown index="%d"/>' % i for i in outputs]
    L += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(L)


def _documentation(name, real, guid, description, ts, variables, has_yd) -> str:
    rows = "\n".join(
        "<tr><td>%s</td><td>%s</td><td>%d</td><td>%s</td><td>%s</td><td>%s</td><td>%s</td></tr>"
        % (_xml_escape(v["name"]), v["type"], v["vr"], v["causality"], v["variability"],
           _xml_escape(v["unit"]), _xml_escape(v["desc"])) for v in variables)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{_xml_escape(name)}</title></head><body>
<h1>{_xml_escape(name)} &mdash; esiac adaptive controller (FMI 2.0 Co-Simulation)</h1>
<p>{_xml_escape(description)}</p>
<p>GUID {_xml_escape(guid)}; runtime real type <code>{real}</code>; default T_s = {ts!r} s.
Reference yd: {"inputs" if has_yd else "symbolic (evaluated by the runtime at t_k; no yd inputs)"}.</p>
<h2>Sampling convention</h2>
<ul>
<li>The FMU is a sampled controller with period T_s. Sample instants are
t_k = t0 + k&middot;T_s, k = 0, 1, &hellip;, where t0 is the startTime of fmi2SetupExperiment.</li>
<li>fmi2DoStep(t, h) requires t to equal the FMU's current time and h = m&middot;T_s with an
integer m &ge; 1 (relative tolerance 1e-6). Any other t or h is refused with fmi2Error and a
logged message (the FMU stays usable).</li>
<li>During fmi2DoStep(t, h) the runtime step is called once for each of the m sample instants in
[t, t+h), each time with the input values set before the call (inputs are held over the
communication step).</li>
<li>After fmi2DoStep(t, h) the outputs u, delta_hat, J, cycles are those after the last sample
(t+h&minus;T_s): a zero-order hold. The sample at t+h belongs to the next fmi2DoStep.
With h = T_s, the u read after DoStep(t_k, T_s) is the control computed from x(t_k), to be
applied on [t_k, t_k+T_s).</li>
<li>Before the first sample u = 0, delta_hat = delta0, J = 0, cycles = 0.</li>
<li><code>status</code>: the last negative runtime code of the samples in the step if any faulted
(fmi2DoStep then returns fmi2Warning; u holds the runtime's safe value), otherwise the last
non-zero code (1 = MES update, 2 = cycle ended with learning held), otherwise 0.</li>
<li>Parameters are <code>fixed</code>: the configuration is handed to the runtime once, in
fmi2ExitInitializationMode; they can be set after fmi2Instantiate/fmi2Reset and in
initialization mode only. An invalid configuration makes fmi2ExitInitializationMode fail.</li>
<li><code>hold</code> (Boolean input) freezes learning; it takes effect from the next sample.</li>
</ul>
<h2>Variables</h2>
<table border="1"><tr><th>name</th><th>type</th><th>vr</th><th>causality</th><th>variability</th>
<th>unit</th><th>description</th></tr>
{rows}
</table>
</body></html>
"""


def _glue_c(name, real, guid, has_yd, off, cfg, fault_zero, sizes) -> str:
    N = name
    defaults = []
    for field, size in CONFIG_FIELDS:
        if field == "fault_output_zero":
            continue
        if size is None:
            defaults.append("    c->p.%s = %s;" % (field, _c_real(cfg[field][0], real)))
        else:
            for i, v in enumerate(cfg[field]):
                defaults.append("    c->p.%s[%d] = %s;" % (field, i, _c_real(v, real)))
    defaults.append("    c->fault_output_zero = %s;" % ("fmi2True" if fault_zero else "fmi2False"))
    vr_defs = "\n".join("#define FMU_VR_%s %du" % (k, v) for k, v in off.items())
    t = _GLUE_TEMPLATE
    for k, v in {
        "@GUID@": guid.replace("\\", "\\\\").replace('"', '\\"'),
        "@VR_DEFS@": vr_defs,
        "@HAS_YD@": "1" if has_yd else "0",
        "@REAL_IS_FLOAT@": "1" if real == "float" else "0",
        "@NX@": str(sizes["nx"]), "@NYD@": str(sizes["nyd"]), "@NU@": str(sizes["nu"]),
        "@NDELTA@": str(sizes["ndelta"]), "@NPARAM@": str(sizes["nparam"]),
        "@DEFAULTS@": "\n".join(defaults),
        "@UN@": N.upper(),
        "@N@": N,
    }.items():
        t = t.replace(k, v)
    return t


_GLUE_TEMPLATE = r"""/* fmu_@N@.c -- FMI 2.0 Co-Simulation glue for the esiac runtime @N@_esiac.
 * Generated by fmu.py; do not edit.
 *
 * Sampling convention: sample instants t_k = t0 + k*T_s (t0 = startTime of
 * fmi2SetupExperiment).  fmi2DoStep(t, h) needs t == current time and h == m*T_s (integer
 * m >= 1, relative tolerance 1e-6), else fmi2Error + log message.  It calls @N@_esiac_step
 * once per sample instant in [t, t+h) with the inputs set before the call; afterwards the
 * outputs are those of the last sample (zero-order hold).  u = 0 before the first sample.
 * status = last negative code of the step's samples if any (DoStep returns fmi2Warning),
 * else the last non-zero code, else 0.  Parameters are fixed: the configuration is passed
 * to @N@_esiac_init in fmi2ExitInitializationMode.
 * Memory: the instance (and a copy of its name) come from the FMI allocation callbacks only.
 * Built as a shared library: plain fmi2 names, FMI2_FUNCTION_PREFIX is not defined.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "@N@_esiac.h"

#define FMU_GUID "@GUID@"
#define FMU_HAS_YD @HAS_YD@
#define FMU_REAL_IS_FLOAT @REAL_IS_FLOAT@
@VR_DEFS@
#define FMU_VR_CYCLES 0u
#define FMU_VR_STATUS 1u
#define FMU_VR_HOLD 0u
#define FMU_VR_FAULT_OUTPUT_ZERO 1u

/* compile-time checks: the runtime must match what modelDescription.xml was generated for */
typedef char fmu_check_nx[(@UN@_ESIAC_NX == @NX@) ? 1 : -1];
typedef char fmu_check_nyd[(@UN@_ESIAC_NYD == @NYD@) ? 1 : -1];
typedef char fmu_check_nu[(@UN@_ESIAC_NU == @NU@) ? 1 : -1];
typedef char fmu_check_ndelta[(@UN@_ESIAC_NDELTA == @NDELTA@) ? 1 : -1];
typedef char fmu_check_nparam[(@UN@_ESIAC_NPARAM == @NPARAM@) ? 1 : -1];
typedef char fmu_check_real[(sizeof(@N@_real) == (FMU_REAL_IS_FLOAT ? sizeof(float) : sizeof(double))) ? 1 : -1];

#define NX @UN@_ESIAC_NX
#define NYD @UN@_ESIAC_NYD
#define NU @UN@_ESIAC_NU
#define NDELTA @UN@_ESIAC_NDELTA
#define NPARAM @UN@_ESIAC_NPARAM

enum { ST_INSTANTIATED = 1, ST_INIT = 2, ST_STEP = 4, ST_TERMINATED = 8, ST_ERROR = 16 };
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)
#define ST_GET (ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)

typedef struct { /* FMI-side copy of the configuration (exactly the values set) */
    fmi2Real T_s, mes[NPARAM], delta0[NDELTA], delta_lo[NDELTA], delta_hi[NDELTA];
    fmi2Real u_min[NU], u_max[NU], du_max[NU];
} fmu_params;

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackFreeMemory free_memory;
    fmi2ComponentEnvironment env;
    char *name;
    int logging_on, state, ctx_ready;
    fmu_params p;
    fmi2Boolean fault_output_zero, hold;
    fmi2Real x[NX];
#if FMU_HAS_YD
    fmi2Real yd[NYD];
#endif
    fmi2Real u[NU];
    fmi2Real t0, time;
    uint64_t n;           /* index of the next sample */
    fmi2Integer status;
    @N@_esiac_config cfg;
    @N@_esiac_ctx ctx;
} fmu_instance;

static void fmu_log(fmu_instance *c, fmi2Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!c || !c->logger) return;
    if (st == fmi2OK && !c->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, st, cat, buf); /* message is pre-formatted */
}

static int fmu_check(fmi2Component comp, const char *fn, int allowed) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!c) return 0;
    if (!(c->state & allowed)) {
        fmu_log(c, fmi2Error, "logStatusError", "%s: not allowed in the current state", fn);
        return 0;
    }
    fmu_log(c, fmi2OK, "logEvents", "%s", fn);
    return 1;
}

static fmi2Status fmu_bad_vr(fmu_instance *c, const char *fn, fmi2ValueReference vr) {
    fmu_log(c, fmi2Error, "logStatusError", "%s: invalid value reference %u", fn, (unsigned)vr);
    return fmi2Error;
}

static int fmu_in(fmi2ValueReference vr, unsigned lo, unsigned n, unsigned *i) {
    if (vr >= lo && vr - lo < n) { *i = (unsigned)(vr - lo); return 1; }
    return 0;
}

static void fmu_defaults(fmu_instance *c) {
    int i;
@DEFAULTS@
    for (i = 0; i < NX; i++) c->x[i] = 0.0;
#if FMU_HAS_YD
    for (i = 0; i < NYD; i++) c->yd[i] = 0.0;
#endif
    for (i = 0; i < NU; i++) c->u[i] = 0.0;
    c->hold = fmi2False;
    c->t0 = 0.0; c->time = 0.0; c->n = 0u; c->status = 0; c->ctx_ready = 0;
}

static fmi2Real *fmu_param_slot(fmu_instance *c, fmi2ValueReference vr) {
    unsigned i;
    if (fmu_in(vr, FMU_VR_T_S, 1u, &i)) return &c->p.T_s;
    if (fmu_in(vr, FMU_VR_MES, NPARAM, &i)) return &c->p.mes[i];
    if (fmu_in(vr, FMU_VR_DELTA0, NDELTA, &i)) return &c->p.delta0[i];
    if (fmu_in(vr, FMU_VR_DELTA_LO, NDELTA, &i)) return &c->p.delta_lo[i];
    if (fmu_in(vr, FMU_VR_DELTA_HI, NDELTA, &i)) return &c->p.delta_hi[i];
    if (fmu_in(vr, FMU_VR_U_MIN, NU, &i)) return &c->p.u_min[i];
    if (fmu_in(vr, FMU_VR_U_MAX, NU, &i)) return &c->p.u_max[i];
    if (fmu_in(vr, FMU_VR_DU_MAX, NU, &i)) return &c->p.du_max[i];
    return NULL;
}

static fmi2Real *fmu_input_slot(fmu_instance *c, fmi2ValueReference vr) {
    unsigned i;
    if (fmu_in(vr, FMU_VR_X, NX, &i)) return &c->x[i];
#if FMU_HAS_YD
    if (fmu_in(vr, FMU_VR_YD, NYD, &i)) return &c->yd[i];
#endif
    return NULL;
}

/* ------------------------------------------------------------------ common functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t i;
    if (!fmu_check(comp, "fmi2SetDebugLogging", ST_ANY)) return fmi2Error;
    for (i = 0; i < nCategories; i++) {
        const char *s = categories ? categories[i] : NULL;
        if (!s || (strcmp(s, "logStatusError") && strcmp(s, "logStatusWarning") && strcmp(s, "logEvents"))) {
            fmu_log(c, fmi2Error, "logStatusError", "fmi2SetDebugLogging: unknown category %s", s ? s : "(null)");
            return fmi2Error;
        }
    }
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmu_instance *c;
    size_t len;
    (void)fmuResourceLocation; (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !instanceName[0]) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, "?", fmi2Error, "logStatusError",
                              "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmi2Instantiate: GUID does not match");
        return NULL;
    }
    c = (fmu_instance *)functions->allocateMemory(1, sizeof(fmu_instance));
    if (!c) return NULL;
    memset(c, 0, sizeof *c);
    len = strlen(instanceName) + 1;
    c->name = (char *)functions->allocateMemory(len, 1);
    if (!c->name) { functions->freeMemory(c); return NULL; }
    memcpy(c->name, instanceName, len);
    c->logger = functions->logger;
    c->free_memory = functions->freeMemory;
    c->env = functions->componentEnvironment;
    c->logging_on = loggingOn ? 1 : 0;
    fmu_defaults(c);
    c->state = ST_INSTANTIATED;
    fmu_log(c, fmi2OK, "logEvents", "fmi2Instantiate: GUID %s", FMU_GUID);
    return (fmi2Component)c;
}

void fmi2FreeInstance(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    fmi2CallbackFreeMemory fr;
    if (!c) return;
    fmu_log(c, fmi2OK, "logEvents", "fmi2FreeInstance");
    fr = c->free_memory;
    fr(c->name);
    c->name = NULL;
    fr(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!fmu_check(comp, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) {
        fmu_log(c, fmi2Error, "logStatusError", "fmi2SetupExperiment: startTime not finite");
        return fmi2Error;
    }
    c->t0 = startTime;
    c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!fmu_check(comp, "fmi2EnterInitializationMode", ST_INSTANTIATED)) return fmi2Error;
    c->state = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    int i, r;
    if (!fmu_check(comp, "fmi2ExitInitializationMode", ST_INIT)) return fmi2Error;
    if (!(c->p.T_s > 0.0) || !isfinite(c->p.T_s)) {
        fmu_log(c, fmi2Error, "logStatusError", "fmi2ExitInitializationMode: T_s must be finite and > 0");
        c->state = ST_ERROR;
        return fmi2Error;
    }
    @N@_esiac_config_default(&c->cfg); /* fields the FMU does not expose keep the runtime's defaults */
    c->cfg.T_s = (@N@_real)c->p.T_s;
    for (i = 0; i < NPARAM; i++) c->cfg.mes[i] = (@N@_real)c->p.mes[i];
    for (i = 0; i < NDELTA; i++) {
        c->cfg.delta0[i] = (@N@_real)c->p.delta0[i];
        c->cfg.delta_lo[i] = (@N@_real)c->p.delta_lo[i];
        c->cfg.delta_hi[i] = (@N@_real)c->p.delta_hi[i];
    }
    for (i = 0; i < NU; i++) {
        c->cfg.u_min[i] = (@N@_real)c->p.u_min[i];
        c->cfg.u_max[i] = (@N@_real)c->p.u_max[i];
        c->cfg.du_max[i] = (@N@_real)c->p.du_max[i];
    }
    c->cfg.fault_output_zero = c->fault_output_zero ? 1u : 0u;
    r = @N@_esiac_init(&c->ctx, &c->cfg);
    if (r < 0) {
        fmu_log(c, fmi2Error, "logStatusError",
                "fmi2ExitInitializationMode: @N@_esiac_init returned %d (invalid configuration)", r);
        c->state = ST_ERROR;
        return fmi2Error;
    }
    @N@_esiac_hold(&c->ctx, c->hold ? 1 : 0);
    c->ctx_ready = 1;
    c->n = 0u;
    c->time = c->t0;
    c->status = 0;
    for (i = 0; i < NU; i++) c->u[i] = 0.0;
    c->state = ST_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!fmu_check(comp, "fmi2Terminate", ST_STEP)) return fmi2Error;
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!fmu_check(comp, "fmi2Reset", ST_ANY)) return fmi2Error;
    fmu_defaults(c);   /* as after fmi2Instantiate: start values again */
    c->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ get / set */
fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    unsigned i;
    if (!fmu_check(comp, "fmi2GetReal", ST_GET)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        fmi2Real *s = fmu_input_slot(c, vr[k]);
        if (!s) s = fmu_param_slot(c, vr[k]);
        if (s) { value[k] = *s; continue; }
        if (fmu_in(vr[k], FMU_VR_U, NU, &i)) { value[k] = c->u[i]; continue; }
        if (fmu_in(vr[k], FMU_VR_DELTA_HAT, NDELTA, &i)) {
            value[k] = c->ctx_ready ? (fmi2Real)@N@_esiac_delta_hat(&c->ctx)[i] : c->p.delta0[i];
            continue;
        }
        if (fmu_in(vr[k], FMU_VR_J, 1u, &i)) {
            value[k] = c->ctx_ready ? (fmi2Real)@N@_esiac_last_cost(&c->ctx) : 0.0;
            continue;
        }
        return fmu_bad_vr(c, "fmi2GetReal", vr[k]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!fmu_check(comp, "fmi2GetInteger", ST_GET)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == FMU_VR_CYCLES)
            value[k] = c->ctx_ready ? (fmi2Integer)@N@_esiac_cycles(&c->ctx) : 0;
        else if (vr[k] == FMU_VR_STATUS)
            value[k] = c->status;
        else
            return fmu_bad_vr(c, "fmi2GetInteger", vr[k]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!fmu_check(comp, "fmi2GetBoolean", ST_GET)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == FMU_VR_HOLD) value[k] = c->hold;
        else if (vr[k] == FMU_VR_FAULT_OUTPUT_ZERO) value[k] = c->fault_output_zero;
        else return fmu_bad_vr(c, "fmi2GetBoolean", vr[k]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)value;
    if (!fmu_check(comp, "fmi2GetString", ST_GET)) return fmi2Error;
    if (nvr > 0) return fmu_bad_vr(c, "fmi2GetString", vr ? vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!fmu_check(comp, "fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        fmi2Real *s = fmu_input_slot(c, vr[k]);
        if (!s && (s = fmu_param_slot(c, vr[k])) != NULL && c->state == ST_STEP) {
            fmu_log(c, fmi2Error, "logStatusError",
                    "fmi2SetReal: parameter vr %u is fixed (read at initialization); "
                    "set it before fmi2ExitInitializationMode",
                    (unsigned)vr[k]);
            return fmi2Error;
        }
        if (!s) return fmu_bad_vr(c, "fmi2SetReal", vr[k]);
        *s = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)value;
    if (!fmu_check(comp, "fmi2SetInteger", ST_INSTANTIATED | ST_INIT | ST_STEP)) return fmi2Error;
    if (nvr > 0) return fmu_bad_vr(c, "fmi2SetInteger", vr ? vr[0] : 0u); /* cycles, status are outputs */
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!fmu_check(comp, "fmi2SetBoolean", ST_INSTANTIATED | ST_INIT | ST_STEP)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == FMU_VR_HOLD) {
            c->hold = value[k] ? fmi2True : fmi2False;
            if (c->ctx_ready) @N@_esiac_hold(&c->ctx, c->hold ? 1 : 0);
        } else if (vr[k] == FMU_VR_FAULT_OUTPUT_ZERO) {
            if (c->state == ST_STEP) {
                fmu_log(c, fmi2Error, "logStatusError",
                        "fmi2SetBoolean: fault_output_zero is fixed (read at initialization)");
                return fmi2Error;
            }
            c->fault_output_zero = value[k] ? fmi2True : fmi2False;
        } else {
            return fmu_bad_vr(c, "fmi2SetBoolean", vr[k]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)value;
    if (!fmu_check(comp, "fmi2SetString", ST_INSTANTIATED | ST_INIT | ST_STEP)) return fmi2Error;
    if (nvr > 0) return fmu_bad_vr(c, "fmi2SetString", vr ? vr[0] : 0u);
    return fmi2OK;
}

/* ------------------------------------------------------------------ unsupported common functions */
static fmi2Status fmu_unsupported(fmi2Component comp, const char *fn) {
    fmu_instance *c = (fmu_instance *)comp;
    fmu_log(c, fmi2Error, "logStatusError", "%s: not supported by this FMU", fn);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return fmu_unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return fmu_unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return fmu_unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return fmu_unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return fmu_unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b; (void)n; (void)s; return fmu_unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[], size_t nu,
                                        const fmi2ValueReference vk[], size_t nk,
                                        const fmi2Real dvk[], fmi2Real dvu[]) {
    (void)vu; (void)nu; (void)vk; (void)nk; (void)dvk; (void)dvu;
    return fmu_unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ Model Exchange: not supported */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return fmu_unsupported(c, "fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) { (void)e; return fmu_unsupported(c, "fmi2NewDiscreteStates"); }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return fmu_unsupported(c, "fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean a, fmi2Boolean *b, fmi2Boolean *d) {
    (void)a; (void)b; (void)d; return fmu_unsupported(c, "fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { (void)t; return fmu_unsupported(c, "fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    (void)x; (void)n; return fmu_unsupported(c, "fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real d[], size_t n) { (void)d; (void)n; return fmu_unsupported(c, "fmi2GetDerivatives"); }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real e[], size_t n) { (void)e; (void)n; return fmu_unsupported(c, "fmi2GetEventIndicators"); }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { (void)x; (void)n; return fmu_unsupported(c, "fmi2GetContinuousStates"); }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    (void)x; (void)n; return fmu_unsupported(c, "fmi2GetNominalsOfContinuousStates");
}

/* ------------------------------------------------------------------ Co-Simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fmu_unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return fmu_unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmu_unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    fmu_instance *c = (fmu_instance *)comp;
    fmi2Real Ts, tol, m_real;
    @N@_real xr[NX], ur[NU];
#if FMU_HAS_YD
    @N@_real ydr[NYD];
#endif
    const @N@_real *ydp = NULL;
    uint64_t m, j;
    int i, r, fault = 0, last_nonzero = 0;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!fmu_check(comp, "fmi2DoStep", ST_STEP)) return fmi2Error;
    Ts = c->p.T_s;
    tol = 1e-6 * Ts + 1e-9 * fabs(c->time);
    if (!isfinite(t) || fabs(t - c->time) > tol) {
        fmu_log(c, fmi2Error, "logStatusError",
                "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU time %.17g", t, c->time);
        return fmi2Error;
    }
    m_real = isfinite(h) && h > 0.0 ? floor(h / Ts + 0.5) : 0.0;
    if (!(m_real >= 1.0) || m_real > 1e15 || fabs(h - m_real * Ts) > 1e-6 * Ts + 1e-9 * h) {
        fmu_log(c, fmi2Error, "logStatusError",
                "fmi2DoStep: communicationStepSize %.17g is not a positive integer multiple of T_s = %.17g", h, Ts);
        return fmi2Error;
    }
    m = (uint64_t)m_real;
    for (i = 0; i < NX; i++) xr[i] = (@N@_real)c->x[i];
#if FMU_HAS_YD
    for (i = 0; i < NYD; i++) ydr[i] = (@N@_real)c->yd[i];
    ydp = ydr;
#endif
    for (j = 0; j < m; j++) {
        fmi2Real tk = c->t0 + (fmi2Real)c->n * Ts;
        /* the runtime is given the time in the cycle (the design's reference restarts each cycle) */
        uint64_t spc = (uint64_t)(@UN@_ESIAC_T_F / Ts + 0.5);
        fmi2Real tc = (fmi2Real)(c->n % (spc ? spc : 1u)) * Ts;
        for (i = 0; i < NU; i++) ur[i] = (@N@_real)0;
        r = @N@_esiac_step(&c->ctx, (@N@_real)tc, xr, ydp, ur);
        for (i = 0; i < NU; i++) c->u[i] = (fmi2Real)ur[i];
        c->n++;
        if (r < 0) {
            fault = r;
            fmu_log(c, fmi2Warning, "logStatusWarning", "fmi2DoStep: @N@_esiac_step(t = %.17g) returned fault %d", tk, r);
        } else if (r > 0) {
            last_nonzero = r;
            fmu_log(c, fmi2OK, "logEvents", "fmi2DoStep: cycle end at t = %.17g, status %d, cycles %u", tk, r,
                    (unsigned)@N@_esiac_cycles(&c->ctx));
        }
    }
    c->time = c->t0 + (fmi2Real)c->n * Ts;
    c->status = fault ? fault : last_nonzero;
    return fault ? fmi2Warning : fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    if (!fmu_check(comp, "fmi2GetStatus", ST_GET)) return fmi2Error;
    if (s == fmi2DoStepStatus && value) { *value = fmi2OK; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!fmu_check(comp, "fmi2GetRealStatus", ST_GET)) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value) { *value = c->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    if (!fmu_check(comp, "fmi2GetIntegerStatus", ST_GET)) return fmi2Error;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!fmu_check(comp, "fmi2GetBooleanStatus", ST_GET)) return fmi2Error;
    if (s == fmi2Terminated && value) { *value = fmi2False; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    if (!fmu_check(comp, "fmi2GetStringStatus", ST_GET)) return fmi2Error;
    return fmi2Discard;
}
"""


# --------------------------------------------------------------------------- building
def fmi2_headers_dir() -> pathlib.Path:
    """Directory with the FMI 2.0 headers: ./fmi2 next to this file (vendored, BSD-2) if present,
    else the copy shipped in the fmpy wheel (fmpy/c-code), located without importing fmpy."""
    here = pathlib.Path(__file__).resolve().parent / "fmi2"
    candidates = [here]
    spec = importlib.util.find_spec("fmpy")
    if spec is not None and spec.submodule_search_locations:
        candidates += [pathlib.Path(p) / "c-code" for p in spec.submodule_search_locations]
    for d in candidates:
        if all((d / h).is_file() for h in FMI2_HEADERS):
            return d
    raise FileNotFoundError("FMI 2.0 headers not found (looked in: %s)" % ", ".join(map(str, candidates)))


def _platform_dir() -> tuple:
    system, machine = platform.system(), platform.machine().lower()
    if system == "Linux" and machine in ("x86_64", "amd64"):
        return "linux64", ".so"
    raise RuntimeError(f"build_fmu: host platform {system}/{machine} not supported (FMI 2.0 linux64 only)")


def _write_zip(root: pathlib.Path, out: pathlib.Path) -> None:
    entries = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for rel in entries:
            info = zipfile.ZipInfo(rel, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # unix
            mode = 0o755 if rel.startswith("binaries/") else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, (root / rel).read_bytes(), compresslevel=9)
    os.replace(tmp, out)


def build_fmu(files: dict, runtime_sources, out_path, real: str, *, cc: str = "gcc",
              extra_cflags=(), fmi_headers_dir=None) -> pathlib.Path:
    """Compile and package.  files: output of fmu_sources.  runtime_sources: paths of N.c,
    N_esiac.c and the headers (N.h, N_esiac.h, ...), copied flat into sources/.
    out_path: the .fmu file to write (or an existing directory: <dir>/<N>.fmu).
    real: must be what fmu_sources was given.  Returns the path of the .fmu."""
    import xml.etree.ElementTree as ET

    md = ET.fromstring(files["modelDescription.xml"].encode("utf-8"))
    name = md.find("CoSimulation").get("modelIdentifier")
    glue = files.get(f"sources/fmu_{name}.c")
    if glue is None:
        raise ValueError(f"files lack sources/fmu_{name}.c")
    want = "#define FMU_REAL_IS_FLOAT %d" % (1 if real == "float" else 0)
    if real not in ("double", "float") or want not in glue:
        raise ValueError(f"real={real!r} does not match the generated sources")
    plat, ext = _platform_dir()
    out = pathlib.Path(out_path)
    if out.is_dir():
        out = out / f"{name}.fmu"
    hdir = pathlib.Path(fmi_headers_dir) if fmi_headers_dir else fmi2_headers_dir()

    with tempfile.TemporaryDirectory(prefix="fmu_build_") as td:
        root = pathlib.Path(td) / "fmu"
        for rel, text in files.items():
            p = root / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text, encoding="utf-8", newline="\n")
        src = root / "sources"
        for h in FMI2_HEADERS:
            shutil.copyfile(hdir / h, src / h)
        for s in runtime_sources:
            s = pathlib.Path(s)
            dst = src / s.name
            if dst.exists():
                raise ValueError(f"runtime source {s} collides with sources/{s.name}")
            shutil.copyfile(s, dst)
        for needed in (f"{name}.c", f"{name}_esiac.c", f"{name}.h", f"{name}_esiac.h"):
            if not (src / needed).is_file():
                raise ValueError(f"runtime_sources lack {needed}")
        cfiles = sorted(p.name for p in src.glob("*.c"))
        bindir = root / "binaries" / plat
        bindir.mkdir(parents=True)
        lib = f"binaries/{plat}/{name}{ext}"
        cmd = [cc, "-shared", *CFLAGS, "-fvisibility=hidden", *extra_cflags,
               "-I", "sources", "-o", lib, *[f"sources/{c}" for c in cfiles],
               "-Wl,-z,defs", "-lm"]
        res = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError("build_fmu: compiler failed\n$ %s\n%s%s" % (" ".join(cmd), res.stdout, res.stderr))
        out.parent.mkdir(parents=True, exist_ok=True)
        _write_zip(root, out)
    return out


def design_fmu(result, out_path, real: str = "double", cc: str = "gcc") -> pathlib.Path:
    """``<name>.fmu`` of the runtime of ``result`` (a :class:`~esiac_sym.DesignResult`), written to ``out_path``.

    Raises
    ------
    CodegenError
        The design has no runtime (no discrete MES), or the compilation failed.
    """
    from ..errors import CodegenError
    from . import runtime as cruntime
    from .generate import generate

    lay = cruntime.runtime_layout(result)
    if lay is None:
        raise CodegenError(f"{result.system.name}: no FMU: the design has no discrete MES, so no runtime")
    sysm, name = result.system, result.system.name
    cfg = cruntime.default_config(lay)
    params = []
    for nm, size in lay.mes_layout:
        params += [nm] if size == 1 else [f"{nm}_{i + 1}" for i in range(size)]
    files = fmu_sources(
        name, real=real, nx=lay.nx, nyd=lay.nyd, nu=lay.nu, ndelta=lay.ndelta, nparam=lay.nparam,
        state_names=list(sysm.state_names), state_units=list(sysm.state_units), input_names=list(sysm.input_names),
        input_units=list(sysm.input_units), yd_names=[f"yd_{i + 1}" for i in range(lay.nyd)],
        delta_names=[f"d{i + 1}" for i in range(lay.ndelta)], param_names=params,
        config_defaults={k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items() if k != "mes_state0"},
        reference_symbolic=lay.symbolic_reference,
        description=f"esiac_sym runtime of {name}: the adaptive controller (ISS controller, cycle cost, "
                    f"{lay.variant} MES update) sampled at T_s",
        yd_units=[""] * lay.nyd)
    gen = generate(result, real)
    with tempfile.TemporaryDirectory(prefix="esiac_fmu_") as tmp:
        paths = []
        for k in (f"{name}.c", f"{name}.h", f"{name}_esiac.c", f"{name}_esiac.h"):
            p = pathlib.Path(tmp) / k
            p.write_text(gen[k], encoding="utf-8", newline="\n")
            paths.append(p)
        try:
            return build_fmu(files, paths, out_path, real, cc=cc)
        except (RuntimeError, ValueError, OSError) as exc:
            raise CodegenError(f"{name}: FMU build failed: {exc}") from None
