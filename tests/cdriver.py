"""Build and run tests/stress_driver.c against a generated folder; measure stack use.

Everything is driven from the folder's ``manifest.json`` (as an outside program would) through the
public API of :mod:`esiac_sym.codegen.build`; compilers and tools are called as argument lists.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from esiac_sym.codegen import build as cbuild

HERE = os.path.dirname(os.path.abspath(__file__))
DRIVER = os.path.join(HERE, "stress_driver.c")
SANITIZE = ("-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined", "-fsanitize=float-cast-overflow",
            "-fno-sanitize-recover=all")
SANITIZER_ENV = {
    "ASAN_OPTIONS": "halt_on_error=1:abort_on_error=0:detect_leaks=1:detect_stack_use_after_return=1:"
                    "strict_init_order=1:check_initialization_order=1",
    "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1:report_error_type=1",
}
VALGRIND = ("valgrind", "-q", "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all",
            "--show-leak-kinds=all", "--track-origins=yes")
NP_REAL = {"double": np.float64, "float": np.float32}
NP_BITS = {"double": np.uint64, "float": np.uint32}
SENTINEL = {"double": 0x7FF00000DEADBEEF, "float": 0x7F80BEEF}
#: Edge values: zeros (both signs), huge, tiny (normal and subnormal), the largest finite.
EDGE = {
    "double": (0.0, -0.0, 1e300, -1e300, 1e-300, -1e-300, 5e-324, -5e-324, 2.2250738585072014e-308,
               1.7976931348623157e308, -1.7976931348623157e308),
    "float": (0.0, -0.0, 1e30, -1e30, 1e-30, -1e-30, 1.4e-45, -1.4e-45, 1e-40, 3.4028234663852886e38,
              -3.4028234663852886e38),
}
NONFINITE = (float("nan"), float("inf"), float("-inf"))


def need(tool: str) -> Optional[str]:
    """Path of ``tool``; in CI (every tool installed by .ci/run) a missing one is an error, not a skip."""
    path = shutil.which(tool)
    if path is None and os.environ.get("CI"):
        raise AssertionError(f"CI needs {tool} (installed by .ci/run)")
    return path


def sanitizers_work(cc: str) -> bool:
    """Can ``cc`` build and run a program with :data:`SANITIZE`? (clang needs its runtime, libclang-rt-*-dev.)"""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="esiac_san_") as d:
        src, exe = os.path.join(d, "t.c"), os.path.join(d, "t")
        with open(src, "w", encoding="utf-8") as fh:
            fh.write("int main(void) { return 0; }\n")
        try:
            cbuild.compile_sources([src], exe, cc, list(SANITIZE))
        except Exception:  # noqa: BLE001 - any failure means: no sanitizer build with this compiler
            return False
        return subprocess.run([exe], env=dict(os.environ, **SANITIZER_ENV), capture_output=True,
                              check=False).returncode == 0


# --------------------------------------------------------------------------------------------- the table
def write_table(folder: str, out_dir: str) -> dict:
    """``stress_table.h`` for the generated ``folder``: one entry per manifest function; returns the manifest."""
    man = cbuild.read_manifest(folder)
    name = man["model"]
    lines = [f'#include "{man["header"]}"', f"typedef {name}_real real_t;", f"typedef {name}_int int_t;",
             '#include "stress_driver.h"', ""]
    entries = []

    def pad(v):
        return "{" + ", ".join(str(s) for s in v) + "}" if v else "{0}"

    for i, (sym, e) in enumerate(sorted(man["functions"].items())):
        ins = [a["size"] for a in e["inputs"]]
        outs = [a["size"] for a in e["outputs"]]
        call = [f"in[{k}]" for k in range(len(ins))] + [f"out[{k}]" for k in range(len(outs))]  # arrays, any size
        lines += [f"static int stress_eval_{i}(real_t* const* in, real_t* const* out) {{",
                  f"  return {sym}_eval({', '.join(call)});", "}"]
        entries.append(f'  {{"{sym}", {sym}, {sym}_work, {sym}_n_in, {sym}_n_out, stress_eval_{i}, '
                       f"{len(ins)}, {len(outs)}, {pad(ins)}, {pad(outs)}}}")
    lines += [f"#define STRESS_N_FUNCS {len(entries)}", "static const stress_fn STRESS_FUNCS[] = {",
              ",\n".join(entries), "};", ""]
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "stress_table.h"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    return man


def build_driver(folder: str, out_dir: str, cc: str = "gcc", opt: str = "-O1", extra: Sequence[str] = ()) -> str:
    """Compile the folder's sources (strict flags of its precision, plus ``extra``) and the driver; link."""
    folder = os.path.abspath(folder)
    man = write_table(folder, out_dir)
    objs = []
    for src in man["sources"]:
        obj = os.path.join(out_dir, os.path.splitext(src)[0] + ".o")
        flags = cbuild.compiler_flags(man["real"], opt) + list(extra)
        cbuild.compile_sources([os.path.join(folder, src)], obj, cc, flags, [folder], compile_only=True)
        objs.append(obj)
    drv = os.path.join(out_dir, "stress_driver.o")
    cbuild.compile_sources([DRIVER], drv, cc, ["-std=c99", opt, "-Wall", "-Wextra", "-Werror", *extra],
                           [out_dir, folder, HERE], compile_only=True)
    exe = os.path.join(out_dir, f"stress_{man['model']}.{cc}")
    return cbuild.compile_sources(objs + [drv], exe, cc, list(extra))


# --------------------------------------------------------------------------------------------- records
@dataclass
class Batch:
    """Records for the driver: function index per record and each record's inputs (one array per input)."""

    index: List[int]
    inputs: List[List[np.ndarray]]
    label: List[str]


def functions(man: dict) -> List[Tuple[str, dict]]:
    """Manifest functions in the driver's table order."""
    return sorted(man["functions"].items())


def encode(man: dict, batch: Batch) -> bytes:
    dt = NP_REAL[man["real"]]
    parts = []
    for i, ins in zip(batch.index, batch.inputs):
        parts.append(struct.pack("=i", i))
        parts.append(np.concatenate([np.asarray(v, dtype=float).ravel() for v in ins]).astype(dt).tobytes())
    return b"".join(parts)


@dataclass
class Outcome:
    status: np.ndarray          # (records, 5)
    outputs: List[np.ndarray]   # per record: (4, total outputs) real
    bits: List[np.ndarray]      # the same as unsigned integers


def decode(man: dict, batch: Batch, data: bytes) -> Outcome:
    dt, bt = NP_REAL[man["real"]], NP_BITS[man["real"]]
    fns = functions(man)
    size = np.dtype(dt).itemsize
    status, outs, bits, off = [], [], [], 0
    for i in batch.index:
        n_out = sum(a["size"] for a in fns[i][1]["outputs"])
        status.append(np.frombuffer(data, np.int32, 5, off))
        off += 20
        raw = data[off: off + 4 * n_out * size]
        off += 4 * n_out * size
        outs.append(np.frombuffer(raw, dt).reshape(4, n_out).astype(float))
        bits.append(np.frombuffer(raw, bt).reshape(4, n_out))
    if off != len(data):
        raise AssertionError(f"driver wrote {len(data)} bytes, expected {off}")
    return Outcome(np.array(status).reshape(-1, 5), outs, bits)


def run(exe: str, man: dict, batch: Batch, wrapper: Sequence[str] = (), env: Optional[dict] = None,
        timeout: float = 300) -> Tuple[subprocess.CompletedProcess, Optional[Outcome]]:
    """Run the driver on ``batch``; the outcome is None when it did not exit 0."""
    full_env = dict(os.environ, **(env or {}))
    proc = subprocess.run([*wrapper, exe], input=encode(man, batch), capture_output=True, env=full_env,
                          timeout=timeout, check=False)
    if proc.returncode != 0:
        return proc, None
    return proc, decode(man, batch, proc.stdout)


def stack_painted(exe: str, man: dict, batch: Batch) -> Dict[str, int]:
    """Deepest stack of each function over ``batch`` (painting, libm included); plain builds only."""
    proc = subprocess.run([exe, "--stack"], input=encode(man, batch), capture_output=True, timeout=120, check=True,
                          env=dict(os.environ, LD_BIND_NOW="1"))  # no lazy binding: the resolver saves vector registers
    return {ln.split()[0]: int(ln.split()[1]) for ln in proc.stdout.decode().splitlines()}


# --------------------------------------------------------------------------------------------- stack use
_NODE = re.compile(r'node: \{ title: "(?P<title>[^"]+)" label: "(?P<label>[^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "(?P<src>[^"]+)" targetname: "(?P<dst>[^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \(([^)]+)\)")


@dataclass(frozen=True)
class StackUse:
    """Worst-case stack of one public function by gcc's call graph: own frames only, libm excluded."""

    symbol: str
    entry: int          # ``symbol`` (CasADi convention) through its callees
    eval: int           # ``symbol_eval`` through its callees
    external: Tuple[str, ...]   # functions without a frame size (libm): not counted
    qualifiers: Tuple[str, ...]  # gcc's "static", "dynamic", "dynamic,bounded" of every frame on the paths


def stack_usage(folder: str, out_dir: str, opt: str) -> Dict[str, StackUse]:
    """Compile the folder's sources with ``-fstack-usage -fcallgraph-info=su`` (gcc) and sum frames along calls."""
    folder = os.path.abspath(folder)
    man = cbuild.read_manifest(folder)
    os.makedirs(out_dir, exist_ok=True)
    nodes: Dict[str, Tuple[Optional[int], str]] = {}
    edges: Dict[str, set] = {}
    for src in man["sources"]:
        obj = os.path.join(out_dir, os.path.splitext(src)[0] + ".o")
        cbuild.compile_sources([os.path.join(folder, src)], obj, "gcc",
                               cbuild.compiler_flags(man["real"], opt) + ["-fstack-usage", "-fcallgraph-info=su"],
                               [folder], compile_only=True)
        su = os.path.splitext(obj)[0] + ".su"
        ci = os.path.splitext(obj)[0] + ".ci"
        if not (os.path.exists(su) and os.path.exists(ci)):
            raise AssertionError(f"gcc wrote no {su} / {ci}")
        text = open(ci, encoding="utf-8").read()
        for m in _NODE.finditer(text):
            b = _BYTES.search(m.group("label"))
            if b or m.group("title") not in nodes:  # another unit's external reference keeps the defined frame
                nodes[m.group("title")] = (int(b.group(1)), b.group(2)) if b else (None, "")
        for m in _EDGE.finditer(text):
            edges.setdefault(m.group("src"), set()).add(m.group("dst"))
    by_name = {}
    for title in nodes:
        base = title.rsplit(":", 1)[-1]
        by_name.setdefault(base, title)

    def worst(title: str, seen=()) -> Tuple[int, set, set]:
        size, qual = nodes.get(title, (None, ""))
        if size is None:
            return 0, {title.rsplit(":", 1)[-1]}, set()
        if title in seen:
            raise AssertionError(f"recursion through {title}")
        best, ext, quals = 0, set(), {qual}
        for dst in edges.get(title, ()):
            b, e, q = worst(dst, seen + (title,))
            best, ext, quals = max(best, b), ext | e, quals | q
        return size + best, ext, quals

    out = {}
    for sym in man["functions"]:
        e, ext1, q1 = worst(by_name[sym])
        v, ext2, q2 = worst(by_name[sym + "_eval"])
        out[sym] = StackUse(sym, e, v, tuple(sorted(ext1 | ext2)), tuple(sorted(q1 | q2)))
    return out


def readme_stack_column(folder: str) -> Dict[str, int]:
    """The "stack estimate (bytes)" column of the generated README."""
    text = open(os.path.join(folder, "README.md"), encoding="utf-8").read()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^\| `(\w+)` \|.*\| (\d+) \|$", text, re.M)}


# --------------------------------------------------------------------------------------------- inputs
def reference_function(result, role: str):
    """The design's CasADi function for a generated ``role`` (same inputs and outputs as the C symbol)."""
    import casadi as ca

    if role == "controller":
        return result.controller.controller
    if role == "switching_parts":
        return result.controller.switched
    if role == "reference":
        return result.reference.generator
    if role == "cost_integrand":
        return result.cost_integrand
    if role == "mes_step":
        return result.mes.step
    if role == "runtime_core":
        from esiac_sym.codegen.generate import _runtime_core

        return _runtime_core(result)
    if role == "mes_update":
        from esiac_sym.synthesis.estimator.mes import parametric_step

        return parametric_step(result.mes).function
    if role == "mes_rhs":
        mes = result.mes
        t, s, J = (ca.SX.sym(n, mes.rhs.numel_in(i)) for i, n in enumerate(("t", "state", "J")))
        return ca.Function("rhs", [t, s, J], [mes.rhs(t, s, J), mes.output(t, s)], ["t", "state", "J"],
                           ["dstate", "delta_hat"])
    raise AssertionError(role)


def typical(result, role: str, name: str, size: int, rng) -> np.ndarray:
    """One input inside the design's ranges: x in the domain, yd on (or near) the reference, ..."""
    lo, hi = (np.asarray(b, dtype=float) for b in result.system.domain)
    if name == "x":
        return lo + (hi - lo) * rng.random(size)
    if name == "yd" and result.reference.generator is not None:
        return np.array(result.reference.generator(rng.uniform(-5, 20))).ravel() + rng.uniform(-0.5, 0.5, size)
    if name == "k":
        return np.floor(rng.uniform(0, 1000, size))
    if name == "t":
        return rng.uniform(-5.0, 20.0, size) if role == "reference" else rng.uniform(0.0, 400.0, size)
    if name == "J":
        return rng.uniform(0.0, 10.0, size)
    if name == "p" and role == "mes_update":  # the design's constants, perturbed by up to 20 %; the box as designed
        from esiac_sym.synthesis.estimator.mes import parametric_step

        v = np.array(parametric_step(result.mes).values)
        return np.where(np.isfinite(v), v * rng.uniform(0.8, 1.2, size), v)
    return rng.uniform(-5.0, 5.0, size)


def make_batch(result, man: dict, n_random: int = 200, seed: int = 0) -> Batch:
    """Random, edge and non-finite records for every function of the manifest.

    Labels: ``random``, ``zeros``, ``corner``, ``base`` (a typical record), then for each input entry
    ``edge <input>[j] <v>`` / ``nonfinite <input>[j] <v>`` (that one entry replaced in the ``base`` record
    just before it), and ``all <v>`` (every entry of every input).
    """
    rng = np.random.default_rng(seed)
    real = man["real"]
    lo, hi = (np.asarray(b, dtype=float) for b in result.system.domain)
    b = Batch([], [], [])

    def add(i, ins, label):
        b.index.append(i)
        b.inputs.append([np.asarray(v, dtype=float).copy() for v in ins])
        b.label.append(label)

    for i, (_, e) in enumerate(functions(man)):
        names = [(a["name"], a["size"]) for a in e["inputs"]]

        def draw():
            return [typical(result, e["role"], n, s, rng) for n, s in names]

        for _ in range(n_random):
            add(i, draw(), "random")
        add(i, [np.zeros(s) for _, s in names], "zeros")
        if "x" in dict(names):
            n = len(lo)
            for c in range(min(2 ** n, 64)):
                corner = np.where([(c >> j) & 1 for j in range(n)], hi, lo)
                add(i, [corner if nm == "x" else v for (nm, _), v in zip(names, draw())], "corner")
        for v in EDGE[real] + NONFINITE:
            kind = "edge" if np.isfinite(v) else "nonfinite"
            base = draw()
            for k, (nm, s) in enumerate(names):
                if nm == "p" and e["role"] == "mes_update":
                    continue  # the runtime's configuration: its init refuses edge and non-finite constants
                for j in range(s):
                    add(i, base, "base")
                    ins = [a.copy() for a in base]
                    ins[k][j] = v
                    add(i, ins, f"{kind} {nm}[{j}] {v!r}")
            add(i, [np.full(s, v) for _, s in names], f"all {v!r}")
    return b
