"""The Panda payload example's targets from its committed report: ``python -m benchmarks.payload_targets``.

Reads ``reports/panda_payload/report.json`` (written by ``esiac-design examples/panda_payload.py --verify``) and
prints, per true mass, the MuJoCo run's worst estimate centre error and worst ``J / J_0`` from iteration 20 on
(the README's table). The centre is the estimate without its dither: ``delta_hat(k) - a sin(omega t_f k)``, the
filtered ES's ``th(k)`` wherever the box did not clip the dithered estimate (checked).
"""

from __future__ import annotations

import json
import math
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(path: str = os.path.join(ROOT, "reports", "panda_payload", "report.json"), first: int = 20) -> int:
    with open(path, encoding="utf-8") as fh:
        rec = json.load(fh)
    mes = rec["design"]["mes"]
    a, w, t_f = mes["a"][0], mes["omega"][0], mes["t_f"]
    lo, hi = mes["bounds"]["lo"][0], mes["bounds"]["hi"][0]
    print("| true mass | worst centre error, it. 20-29 | worst J / J_0, it. 20-29 |")
    print("|---|---|---|")
    for sc in rec["scenarios"]:
        mj = sc["mujoco"]
        true = float(sc["scenario"]["delta"][0])
        dh = [row[0] for row in mj["delta_hat_mujoco"]]
        if any(not lo < v < hi for v in dh[first:]):
            raise SystemExit(f"{sc['scenario']['name']}: the box clipped the estimate; its centre is not recoverable")
        err = max(abs(dh[k] - a * math.sin(w * t_f * k) - true) for k in range(first, len(dh)))
        J = mj["J_mujoco"]
        print(f"| {true:g} kg | {err:.3g} kg ({100 * err / true:.2g} %) | {100 * max(J[first:]) / J[0]:.3g} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
