"""How fragile the Panda payload example's estimator is, in CasADi runs: ``python -m benchmarks.payload_estimator``.

``starts`` (default): the example's estimator (``examples/panda_payload.py``) started at 2.4 to 2.6 kg instead of
2.5, on the design model carrying 0.5, 2 and 4 kg (the scenarios' masses; the CasADi runs beside MuJoCo): the
worst centre error from iteration 20 on, as a fraction of its tolerance ``max(5 %, 0.05 kg)`` (<= 1 meets).

``robust``: ``es.tune_over_prior`` with four more starts per plant (the design's moved by -1, +1, -0.4 and +0.4 %
of the prior's width) and a budget of 600 runs: whether any candidate of its grid meets the targets on every plant
from every start, and the time it takes.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STARTS = (2.4, 2.45, 2.48, 2.5, 2.52, 2.55, 2.6)


def _example():
    import esiac_sym as es

    mf = es.load_model_file(os.path.join(ROOT, "examples", "panda_payload.py"))
    return es, mf, es.design(mf.system, mf.design)


def starts() -> int:
    import numpy as np

    from esiac_sym.verify.simulate import simulate

    es, mf, res = _example()
    print("| true mass | " + " | ".join(f"start {d:g} kg" for d in STARTS) + " |")
    print("|---|" + "---|" * len(STARTS))
    for sc in mf.design.scenarios:
        m = float(sc.delta[0])
        row = []
        for d0 in STARTS:
            mes = dataclasses.replace(mf.design.mes, delta0=[d0])
            r = es.design(mf.system, dataclasses.replace(mf.design, scenarios=(), mes=mes), reuse=res)
            s = simulate(r, dataclasses.replace(sc, criteria=()), progress=False)
            c = s.mes_state[:s.iterations, 0]
            row.append(float(np.max(np.abs(c[20:] - m))) / max(0.05 * m, 0.05))
        print(f"| {m:g} kg | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    return 0


def robust() -> int:
    es, mf, res = _example()
    t = time.perf_counter()
    pt = es.tune_over_prior(res, mf.design.scenarios[0], robust=(-0.01, 0.01, -0.004, 0.004), runs=600)
    print(f"{time.perf_counter() - t:.0f} s")
    print("\n".join(pt.lines()))
    return 0


if __name__ == "__main__":
    sys.exit({"starts": starts, "robust": robust}[sys.argv[1] if len(sys.argv) > 1 else "starts"]())
