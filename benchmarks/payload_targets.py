"""The Panda payload example's targets from its committed report: ``python -m benchmarks.payload_targets``.

Reads ``reports/panda_payload/report.json`` (written by ``esiac-design examples/panda_payload.py --verify``) and
prints, per true mass, the MuJoCo run's worst estimate centre error and worst ``J / J_0`` from iteration 20 on
(the README's table). The centre is the estimate without its dither, as the report records it
(``delta_hat_centre_mujoco``: ``delta_hat(k) - a c_k sin(omega t_f k)``, the filtered ES's ``th(k)``; None where
the box clipped the dithered estimate, which counts as unknown and is said).
"""

from __future__ import annotations

import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(path: str = os.path.join(ROOT, "reports", "panda_payload", "report.json"), first: int = 20) -> int:
    with open(path, encoding="utf-8") as fh:
        rec = json.load(fh)
    print("| true mass | worst centre error, it. 20-29 | worst J / J_0, it. 20-29 | mean J / J_0, last 10 |")
    print("|---|---|---|---|")
    for sc in rec["scenarios"]:
        mj = sc["mujoco"]
        true = float(sc["scenario"]["delta"][0])
        centre = [row[0] for row in mj["delta_hat_centre_mujoco"]][first:]
        known = [c for c in centre if c is not None]
        clipped = len(centre) - len(known)
        err = max(abs(c - true) for c in known)
        J = mj["J_mujoco"]
        note = f" ({clipped} iterations clipped by the box)" if clipped else ""
        print(f"| {true:g} kg | {err:.3g} kg ({100 * err / true:.2g} %){note} | {100 * max(J[first:]) / J[0]:.3g} % | "
              f"{100 * sum(J[-10:]) / 10 / J[0]:.3g} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
