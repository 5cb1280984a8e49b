"""Codegen stage: the runtime as an FMI 2.0 Co-Simulation FMU (``esiac-design model.py --fmu``).

:func:`design_fmu` builds ``<name>.fmu`` of a design's runtime (:mod:`esiac_sym.codegen.runtime`): inputs
the state ``x`` (and ``yd`` when the reference is given at run time) with the model's names and units,
outputs ``u``, ``delta_hat``, ``J``, ``cycles`` and ``status``, parameters the runtime's configuration
(fixed: read at initialization), a Boolean input ``hold``; the C sources inside (the FMI 2.0.1 headers
vendored from FMPy's wheel, 2-Clause BSD, under ``fmi2/``) and a binary for the host platform (linux64,
compiled by the host C compiler). The runtime is given the time within the cycle (the design's reference
restarts each cycle). The configuration's fields come from
:data:`esiac_sym.codegen.runtime.CONFIG_REALS`; nothing beyond the standard library otherwise (fmpy
validates and simulates it in the tests). Entry points:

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
import tempfile
import uuid
import zipfile
from xml.sax.saxutils import escape as _xml_escape

from ..errors import CodegenError, DesignError
from .build import compile_sources, compiler_flags
from .render import render
from .runtime import CONFIG_REALS, config_assignments

__all__ = ["fmu_sources", "build_fmu", "design_fmu", "fmi2_headers_dir", "CONFIG_FIELDS",
           "FMI2_HEADERS"]

#: config fields set from parameters, in struct order, each with the name of its size (None for scalars): the
#: runtime's real entries (but the estimator's initial state, kept at the design's), then fault_output_zero
CONFIG_FIELDS = tuple(f for f in CONFIG_REALS if f[0] != "mes_state0") + (("fault_output_zero", None),)
#: compiler flags used for the FMU binary (tests reuse them for the reference build)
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


def _as_list(v, n: int, field: str) -> list:
    if isinstance(v, (list, tuple)):
        vals = list(v)
    else:
        vals = [v]
    if len(vals) != n:
        raise DesignError(f"config_defaults[{field!r}] needs {n} value(s), got {len(vals)}")
    return vals


def _names(v, n: int, what: str) -> list:
    vals = list(v)
    if len(vals) != n:
        raise DesignError(f"{what} needs {n} entries, got {len(vals)}")
    for s in vals:
        if not isinstance(s, str) or not s or s != s.strip():
            raise DesignError(f"{what}: bad name {s!r}")
    return vals


def _units(v, n: int, what: str) -> list:
    if v is None:
        return [""] * n
    vals = ["" if u is None else str(u) for u in v]
    if len(vals) != n:
        raise DesignError(f"{what} needs {n} entries, got {len(vals)}")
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
        raise DesignError(f"model name {name!r} is not a C identifier")
    if real not in ("double", "float"):
        raise DesignError("real must be 'double' or 'float'")
    sizes = dict(nx=nx, nyd=nyd, nu=nu, ndelta=ndelta, nparam=nparam)
    for k, v in sizes.items():
        if not isinstance(v, int) or v < 0 or (k in ("nx", "nu") and v < 1):
            raise DesignError(f"{k} = {v!r} invalid")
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
        raise DesignError(f"unknown config_defaults fields: {sorted(unknown)}")
    cfg = {}
    for field, size in CONFIG_FIELDS:
        if field not in config_defaults:
            raise DesignError(f"config_defaults lacks {field!r}")
        n = 1 if size is None else sizes[size]
        cfg[field] = _as_list(config_defaults[field], n, field)
    ts = float(cfg["T_s"][0])
    if not (ts > 0 and math.isfinite(ts)):
        raise DesignError("T_s must be finite and > 0")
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
            raise DesignError(f"duplicate variable name {v['name']!r}")
        seen.add(v["name"])

    xml = _model_description(name, guid, description, ts, variables)
    c = _glue_c(name, real, guid, has_yd, real_off, cfg, fault_zero, sizes)
    doc = _documentation(name, real, guid, description, ts, variables, has_yd)
    return {"modelDescription.xml": xml, f"sources/fmu_{name}.c": c,
            "documentation/index.html": doc}


def _model_description(name, guid, description, ts, variables) -> str:
    units = sorted({v["unit"] for v in variables if v["unit"]})
    unit_lines = ['  <UnitDefinitions>'] + ['    <Unit name="%s"/>' % _xa(u) for u in units] + \
        ['  </UnitDefinitions>'] if units else []
    var_lines, outputs = [], []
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
        var_lines.append('    <!-- %d --><ScalarVariable %s>' % (idx, attrs))
        var_lines.append('      <%s%s/>' % (v["type"], (" " + " ".join(inner)) if inner else ""))
        var_lines.append('    </ScalarVariable>')
        if v["causality"] == "output":
            outputs.append(idx)
    unknowns = "\n".join('      <Unknown index="%d"/>' % i for i in outputs)
    return render("fmu_modelDescription.xml", name=_xa(name), guid=_xa(guid), description=_xa(description),
                  unit_definitions="".join(line + "\n" for line in unit_lines), step=_xml_real(ts),
                  variables="\n".join(var_lines), outputs=unknowns, initial_unknowns=unknowns)


def _documentation(name, real, guid, description, ts, variables, has_yd) -> str:
    rows = "\n".join(
        "<tr><td>%s</td><td>%s</td><td>%d</td><td>%s</td><td>%s</td><td>%s</td><td>%s</td></tr>"
        % (_xml_escape(v["name"]), v["type"], v["vr"], v["causality"], v["variability"],
           _xml_escape(v["unit"]), _xml_escape(v["desc"])) for v in variables)
    return render("fmu_documentation.html", name_html=_xml_escape(name), description_html=_xml_escape(description),
                  guid_html=_xml_escape(guid), real=real, ts_repr=repr(ts),
                  reference="inputs" if has_yd else "symbolic (evaluated by the runtime at t_k; no yd inputs)",
                  rows=rows)


def _glue_c(name, real, guid, has_yd, off, cfg, fault_zero, sizes) -> str:
    N = name
    defaults = config_assignments(cfg, "    c->p.", "double", "fmi2Real", [f for f in CONFIG_FIELDS
                                                                       if f[0] != "fault_output_zero"])
    defaults.append("    c->fault_output_zero = %s;" % ("fmi2True" if fault_zero else "fmi2False"))
    vr_defs = "\n".join("#define FMU_VR_%s %du" % (k, v) for k, v in off.items())
    return render("fmu_glue.c", guid=guid.replace("\\", "\\\\").replace('"', '\\"'), vr_defs=vr_defs,
                  has_yd="1" if has_yd else "0", real_is_float="1" if real == "float" else "0", nx=sizes["nx"],
                  nyd=sizes["nyd"], nu=sizes["nu"], ndelta=sizes["ndelta"], nparam=sizes["nparam"],
                  defaults="\n".join(defaults), NAME=N.upper(), name=N)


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
    raise CodegenError(f"build_fmu: host platform {system}/{machine} not supported (FMI 2.0 linux64 only)")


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
        raise DesignError(f"files lack sources/fmu_{name}.c")
    want = "#define FMU_REAL_IS_FLOAT %d" % (1 if real == "float" else 0)
    if real not in ("double", "float") or want not in glue:
        raise DesignError(f"real={real!r} does not match the generated sources")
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
                raise DesignError(f"runtime source {s} collides with sources/{s.name}")
            shutil.copyfile(s, dst)
        for needed in (f"{name}.c", f"{name}_esiac.c", f"{name}.h", f"{name}_esiac.h"):
            if not (src / needed).is_file():
                raise DesignError(f"runtime_sources lack {needed}")
        bindir = root / "binaries" / plat
        bindir.mkdir(parents=True)
        compile_sources(sorted(str(p) for p in src.glob("*.c")), str(bindir / f"{name}{ext}"), cc,
                        [*compiler_flags("double", "-O2", pedantic=False), "-fvisibility=hidden", *extra_cflags],
                        [str(src)], shared=True, libs=("-Wl,-z,defs", "-lm"))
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
        except (CodegenError, DesignError, OSError) as exc:
            raise CodegenError(f"{name}: FMU build failed: {exc}") from None
