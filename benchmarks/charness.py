"""A C timing harness for generated functions and hand-written ones, and its build (sections 2, 3, 5).

Every timed function is called through an external symbol of another
translation unit (no inlining into the loop, no LTO), once per iteration, on
inputs cycling through ``M`` stored points (so branch predictors and caches
see varied data, as in a control loop), ``N`` calls per run, ``R`` runs, the
variants interleaved run by run so that they share the machine's noise. One
output entry per call is summed into a ``volatile`` sink. A variant that only
copies an input to the output measures the loop's own cost.

After timing, each variant evaluates every stored point once more and writes
its outputs, so the caller can check that the variants compute the same thing.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np

__all__ = ["Variant", "generated_variant", "copy_variant", "harness_source", "run_harness", "stack_usage"]


@dataclass(frozen=True)
class Variant:
    """One timed function.

    ``call`` is a C statement using ``in`` (const double*, the point's inputs
    concatenated) and ``out`` (double*, the outputs concatenated); ``decl`` is
    whatever it needs at file scope (an include, a prototype, static work
    arrays). ``group`` names the input set (points of one signature).
    """

    label: str
    group: str
    n_in: int
    n_out: int
    call: str
    decl: str = ""


def generated_variant(label: str, group: str, symbol: str, header: str, in_sizes: Sequence[int],
                      out_sizes: Sequence[int]) -> Variant:
    """A generated function ``symbol`` called with CasADi's convention ``symbol(arg, res, iw, w, 0)``."""
    tag = re.sub(r"\W", "_", label)
    decl = (f'#include "{header}"\n'
            f"static const double* arg_{tag}[{symbol}_SZ_ARG];\n"
            f"static double* res_{tag}[{symbol}_SZ_RES];\n"
            f"static long long int iw_{tag}[{symbol}_SZ_IW > 0 ? {symbol}_SZ_IW : 1];\n"
            f"static double w_{tag}[{symbol}_SZ_W > 0 ? {symbol}_SZ_W : 1];\n")
    lines, off = [], 0
    for i, s in enumerate(in_sizes):
        lines.append(f"arg_{tag}[{i}] = in + {off};")
        off += s
    off = 0
    for i, s in enumerate(out_sizes):
        lines.append(f"res_{tag}[{i}] = out + {off};")
        off += s
    lines.append(f"{symbol}(arg_{tag}, res_{tag}, iw_{tag}, w_{tag}, 0);")
    return Variant(label, group, sum(in_sizes), sum(out_sizes), " ".join(lines), decl)


def harness_source(variants: Sequence[Variant], points: int, calls: int, runs: int) -> str:
    """The harness C file; it reads ``inputs_<group>.bin`` and writes ``outputs_<label>.bin`` in its folder."""
    groups: Dict[str, int] = {}
    for v in variants:
        if groups.setdefault(v.group, v.n_in) != v.n_in:
            raise ValueError(f"group {v.group}: inconsistent input sizes")
    max_out = max(v.n_out for v in variants)
    decls = "\n".join(dict.fromkeys(v.decl for v in variants if v.decl))
    fns = "\n".join(f"static void call_{i}(const double* in, double* out) {{ {v.call} }}" for i, v in enumerate(variants))
    reads = "\n".join(f'  double* in_{g} = load("inputs_{g}.bin", {n});' for g, n in groups.items())
    timed = []
    for i, v in enumerate(variants):
        timed.append(f"""    {{
      const double* base = in_{v.group};
      double t0 = now();
      for (long i = 0, j = 0; i < N_CALLS; i++, j = (j + 1 == N_POINTS) ? 0 : j + 1) {{
        call_{i}(base + j * {v.n_in}, out);
        acc += out[0];
      }}
      double t1 = now();
      printf("%s %d %.6f\\n", "{v.label}", rep, (t1 - t0) * 1e9 / N_CALLS);
    }}""")
    dumps = "\n".join(
        f'  dump("outputs_{v.label}.bin", in_{v.group}, {v.n_in}, {v.n_out}, call_{i});' for i, v in enumerate(variants))
    return f"""/* Timing harness written by benchmarks/charness.py; see its docstring. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
{decls}
#define N_POINTS {points}
#define N_CALLS {calls}L
#define N_RUNS {runs}

static double now(void) {{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}}

static double* load(const char* path, int width) {{
  double* p = malloc(sizeof(double) * (size_t)width * N_POINTS);
  FILE* fh = fopen(path, "rb");
  if (!p || !fh || fread(p, sizeof(double), (size_t)width * N_POINTS, fh) != (size_t)width * N_POINTS) {{
    fprintf(stderr, "cannot read %s\\n", path);
    exit(2);
  }}
  fclose(fh);
  return p;
}}

static void dump(const char* path, const double* in, int n_in, int n_out, void (*f)(const double*, double*)) {{
  FILE* fh = fopen(path, "wb");
  double out[{max_out}];
  for (int j = 0; j < N_POINTS; j++) {{
    f(in + (long)j * n_in, out);
    fwrite(out, sizeof(double), (size_t)n_out, fh);
  }}
  fclose(fh);
}}

static void copy_input(const double* in, double* out) {{ out[0] = in[0]; }}

{fns}

int main(void) {{
{reads}
  double out[{max_out}];
  volatile double sink = 0.0;
  double acc = 0.0;
  for (int rep = 0; rep < N_RUNS; rep++) {{
{chr(10).join(timed)}
  }}
  (void)copy_input;
  sink = acc;
  (void)sink;
{dumps}
  return 0;
}}
"""


def run_harness(workdir: str, variants: Sequence[Variant], inputs: Dict[str, np.ndarray], sources: Sequence[str],
                include_dirs: Sequence[str], cc: str, flags: Sequence[str], points: int, calls: int,
                runs: int) -> Tuple[Dict[str, List[float]], Dict[str, np.ndarray]]:
    """Build the harness with ``cc flags`` in ``workdir`` and run it.

    Returns ``{label: [ns per call of each run]}`` and ``{label: outputs (points x n_out)}``.
    """
    from esiac_sym.codegen import build as cbuild

    os.makedirs(workdir, exist_ok=True)
    for group, arr in inputs.items():
        np.ascontiguousarray(arr, dtype=np.float64).tofile(os.path.join(workdir, f"inputs_{group}.bin"))
    src = os.path.join(workdir, "harness.c")
    with open(src, "w", encoding="utf-8") as fh:
        fh.write(harness_source(variants, points, calls, runs))
    exe = os.path.join(workdir, "harness")
    cbuild.compile_sources([src, *sources], exe, cc, list(flags), include_dirs)
    proc = subprocess.run([exe], cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, check=True)
    times: Dict[str, List[float]] = {}
    for line in proc.stdout.splitlines():
        label, _, ns = line.split()
        times.setdefault(label, []).append(float(ns))
    outs = {v.label: np.fromfile(os.path.join(workdir, f"outputs_{v.label}.bin")).reshape(points, v.n_out)
            for v in variants}
    return times, outs


def copy_variant(group: str, n_in: int) -> Variant:
    """The loop's own cost: copy one input to the output."""
    return Variant("loop", group, n_in, 1, "copy_input(in, out);")


def stack_usage(source: str, workdir: str, cc: str, flags: Sequence[str], include_dirs: Sequence[str]) -> Dict[str, int]:
    """Bytes of stack per function of ``source`` compiled with ``-fstack-usage`` (gcc's ``.su`` file)."""
    from esiac_sym.codegen import build as cbuild

    os.makedirs(workdir, exist_ok=True)
    obj = os.path.join(workdir, os.path.splitext(os.path.basename(source))[0] + ".o")
    cbuild.compile_sources([source], obj, cc, [*flags, "-fstack-usage"], include_dirs, compile_only=True)
    su = os.path.splitext(obj)[0] + ".su"
    out: Dict[str, int] = {}
    with open(su, encoding="utf-8") as fh:
        for line in fh:
            parts = line.rstrip("\n").split("\t")
            if len(parts) >= 2:
                out[parts[0].rsplit(":", 1)[-1]] = int(parts[1])
    return out
