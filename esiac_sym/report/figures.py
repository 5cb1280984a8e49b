"""PNG figures of one scenario (matplotlib's Agg canvas, no pyplot state).

The paper's figures: output 1 and its derivatives against the reference (first
and last iteration), ``J`` against iterations with a zoom, estimates against
the true parameters, plus the ISS margin along the run. Takes a
:class:`~esiac_sym.verify.run.ScenarioReport` and a folder; returns the file names.
"""

from __future__ import annotations

import os
from typing import List

import numpy as np

__all__ = ["write_figures"]


def _figure(rows: int, cols: int = 1, size=(7.0, 5.0)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(rows * cols)]
    return fig, axes


def _save(fig, folder, name) -> str:
    fig.tight_layout()
    fig.savefig(os.path.join(folder, name), format="png", metadata={"Software": None})
    return name


def write_figures(rep, folder: str) -> List[str]:
    """The paper's figures for one scenario (PNG); returns the file names."""
    m, sim = rep.metrics, rep.simulation
    res = rep.design
    names = []
    N = sim.iterations
    if N == 0:
        return names
    tag = rep.name
    r1 = res.linearization.relative_degree[0]
    out_name = res.system.output_names[0]
    fig, axes = _figure(r1, 1, (7.0, 2.4 * r1 + 0.6))
    for k, ax in enumerate(axes):
        ax.plot(m.tau, m.xi_ref[0, k], "k--", label="reference")
        ax.plot(m.tau, m.xi[0, k], label="iteration 0")
        if N > 1:
            ax.plot(m.tau, m.xi[N - 1, k], label=f"iteration {N - 1}")
        ax.set_ylabel(out_name + "'" * k)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("tau [s] (time in the cycle)")
    axes[0].set_title(f"{tag}: obtained vs reference trajectories")
    names.append(_save(fig, folder, f"{tag}_tracking.png"))

    fig, axes = _figure(2, 1, (7.0, 5.5))
    k = np.arange(N)
    axes[0].plot(k, m.J, ".-")
    axes[0].set_title(f"{tag}: cost J vs iterations")
    start = min(N - 1, max(1, N // 5))
    axes[1].plot(k[start:], m.J[start:], ".-")
    axes[1].set_title(f"zoom: iterations {start} to {N - 1}")
    for ax in axes:
        ax.set_xlabel("iteration k")
        ax.set_ylabel("J")
        ax.grid(True, alpha=0.3)
    names.append(_save(fig, folder, f"{tag}_cost.png"))

    npar = m.delta_hat.shape[1]
    if npar:
        fig, axes = _figure(npar, 1, (7.0, 2.3 * npar + 0.6))
        for i, ax in enumerate(axes):
            ax.plot(k, m.delta_hat[:, i], ".-", label="estimate")
            ax.plot(k, m.delta_true[:, i], "k--", label="true (cycle mean)")
            ax.set_ylabel(f"Delta_{i + 1}")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_title(f"{tag}: estimates vs true parameters")
        axes[-1].set_xlabel("iteration k")
        names.append(_save(fig, folder, f"{tag}_estimates.png"))

    if m.iss_margin is not None and m.iss_margin.size:
        fig, axes = _figure(2, 1, (7.0, 5.5))
        axes[0].plot(k, m.iss_worst_per_iteration, ".-")
        axes[0].axhline(0.0, color="k", lw=0.8)
        axes[0].set_yscale("symlog", linthresh=1e-9)
        axes[0].set_xlabel("iteration k")
        axes[0].set_ylabel("min over tau of bound - dV/dt")
        axes[0].set_title(f"{tag}: ISS certificate margin ({res.controller.bound_text})")
        worst = int(np.argmin(m.iss_worst_per_iteration))
        axes[1].plot(m.tau, m.iss_margin[worst], label=f"iteration {worst} (worst)")
        axes[1].set_xlabel("tau [s]")
        axes[1].set_ylabel("bound - dV/dt")
        axes[1].set_yscale("symlog", linthresh=1e-9)
        axes[1].grid(True, alpha=0.3)
        axes[1].legend(loc="best", fontsize=8)
        names.append(_save(fig, folder, f"{tag}_iss.png"))
    return names
