"""PNG figures of one scenario (matplotlib's Agg canvas, no pyplot state).

Per scenario, each with the model's units on every axis:

* ``<name>_tracking.png``: every output ``y_i`` against ``y_d,i`` and the
  tracking error ``y_i - y_d,i``, first and last iteration (one row per output);
* ``<name>_derivatives.png`` (when an output has relative degree > 1): the
  derivatives ``y_i^(k)``, ``k = 1 .. r_i - 1``, against the reference's;
* ``<name>_inputs.png``: every input ``u_j(t)``, first and last iteration, with
  dashed lines at the finite actuator limits of ``System.input_limits``;
* ``<name>_cost.png``: ``J`` against the iterations, with a zoom;
* ``<name>_estimates.png`` (when parameters are estimated): ``delta_hat``
  against the true parameters (cycle means);
* ``<name>_iss.png``: the ISS certificate's margin ``bound - dV/dt``, worst
  per iteration and along the worst cycle (log scale where it is positive
  over more than a decade, else linear with the zero line);
* ``<name>_mujoco.png`` (a MuJoCo plant): ``J`` per iteration of the MuJoCo
  run and of the CasADi sampled run, their relative difference against the
  tolerance, and the first output over the last cycle in both runs with their
  difference.

:func:`scenario_figures` returns the :class:`matplotlib.figure.Figure`
objects (for inspection); :func:`write_figures` saves them. PNGs carry no
software version (``metadata={"Software": None}``), so the bytes depend only
on the data and the matplotlib/FreeType build.
"""

from __future__ import annotations

import math
import os
import textwrap
from typing import List, Tuple

import numpy as np

from .describe import casadi_plant, derivative_name, derivative_unit, parameter_labels, parameter_units, unit_label
from .record import centre_errors, estimate_centres

__all__ = ["scenario_figures", "write_figures"]

#: Font sizes and formatter settings, fixed so the figures do not depend on a user's matplotlibrc.
RC = {
    "font.size": 9.0, "axes.titlesize": 9.5, "axes.labelsize": 9.0, "xtick.labelsize": 8.0, "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0, "figure.titlesize": 10.5, "axes.formatter.useoffset": True,
    "axes.formatter.limits": (-3, 4), "axes.formatter.use_mathtext": False, "lines.linewidth": 1.3,
    "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 100, "figure.dpi": 100,
}
_ROW_HEIGHT = 2.0  # inches per row of axes
_TITLE_CHARS_PER_INCH = 11  # characters of the figure title per inch of width (10.5 pt DejaVu Sans, with margin)
_FIRST, _LAST, _SECOND = "C0", "C1", "C2"


def new_figure(rows: int, cols: int, width: float, title: str, sharex: bool = True):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    chars = int(_TITLE_CHARS_PER_INCH * width)  # a long bound or name is wrapped, not clipped
    lines = [ln for part in title.split("\n") for ln in textwrap.wrap(part, width=chars)]
    height = 0.9 + 0.2 * (len(lines) - 1) + _ROW_HEIGHT * rows
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    # fixed margins in inches (matplotlib's constrained layout measures every label twice: two thirds of a
    # figure's time): room for the tick labels and a label on the left and between columns, the title on top
    top, bottom, left, right = 0.45 + 0.2 * (len(lines) - 1), 0.5, 1.0, 0.2
    gap_w, gap_h = 0.95, (0.2 if sharex else 0.8)
    aw = (width - left - right - (cols - 1) * gap_w) / cols
    ah = (height - top - bottom - (rows - 1) * gap_h) / rows
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        wspace=gap_w / aw, hspace=gap_h / ah)
    fig.suptitle("\n".join(lines), y=1 - 0.08 / height, va="top")
    return fig, axes


def _time_label(system) -> str:
    return unit_label("time in the cycle tau", system.time_unit)


def iteration_axis(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
    ax.set_xlabel("iteration k")


#: The longest y label that fits beside one row of a tall figure (about 1.3 in at the default font).
_LABEL_CHARS = 24


def _first_last(ax, tau, first, last, N, **kw) -> None:
    ax.plot(tau, first, color=_FIRST, lw=1.8, label="iteration 0", **kw)
    if N > 1:
        ax.plot(tau, last, color=_LAST, lw=1.0, label=f"iteration {N - 1}", **kw)


def _offsets(rd) -> List[int]:
    return [int(v) for v in np.concatenate([[0], np.cumsum(rd)[:-1]])]


def _tracking(rep):
    m, s = rep.metrics, rep.design.system
    N, rd = rep.simulation.iterations, rep.design.linearization.relative_degree
    fig, ax = new_figure(s.m, 2, 9.0, f"{rep.name}: outputs against the reference and tracking errors")
    for i, off in enumerate(_offsets(rd)):
        name, unit = s.output_names[i], s.output_units[i]
        a, b = ax[i][0], ax[i][1]
        a.plot(m.tau, m.xi_ref[0, off], "k--", lw=1.2, label="reference")
        _first_last(a, m.tau, m.xi[0, off], m.xi[N - 1, off], N)
        a.set_ylabel(unit_label(name, unit))
        err = m.output_error if m.output_error is not None else m.xi[:, off:off + 1] - m.xi_ref[:, off:off + 1]
        j = i if m.output_error is not None else 0
        b.axhline(0.0, color="k", lw=0.6)
        _first_last(b, m.tau, err[0, j], err[N - 1, j], N)
        label = unit_label(f"{name} - {name}_d", unit)
        # the row's output is on its left; a long name's difference would run into the next row
        b.set_ylabel(label if len(label) <= _LABEL_CHARS else unit_label("error", unit))
    ax[0][0].set_title("output y and reference y_d")
    ax[0][1].set_title("tracking error y - y_d")
    ax[0][0].legend(loc="best")
    ax[0][1].legend(loc="best")
    for a in ax[-1]:
        a.set_xlabel(_time_label(s))
    return fig


def _derivatives(rep):
    m, s = rep.metrics, rep.design.system
    N, rd = rep.simulation.iterations, rep.design.linearization.relative_degree
    cols = max(rd) - 1
    fig, ax = new_figure(s.m, cols, 4.5 + 3.0 * cols, f"{rep.name}: derivatives of the outputs against the reference",
                      sharex=len(set(rd)) == 1)
    for i, off in enumerate(_offsets(rd)):
        name = s.output_names[i]
        for k in range(1, cols + 1):
            a = ax[i][k - 1]
            if k >= rd[i]:
                a.set_visible(False)
                continue
            a.plot(m.tau, m.xi_ref[0, off + k], "k--", lw=1.2, label="reference")
            _first_last(a, m.tau, m.xi[0, off + k], m.xi[N - 1, off + k], N)
            a.set_ylabel(unit_label(derivative_name(name, k), derivative_unit(s.output_units[i], k, s.time_unit)))
    for col in range(cols):
        shown = [ax[i][col] for i in range(s.m) if ax[i][col].get_visible()]
        if shown:
            shown[-1].set_xlabel(_time_label(s))
    visible = [a for row in ax for a in row if a.get_visible()]
    visible[0].legend(loc="best")
    return fig


def _inputs(rep):
    m, s = rep.metrics, rep.design.system
    N = rep.simulation.iterations
    lim = s.input_limits
    fig, ax = new_figure(s.p, 1, 7.5, f"{rep.name}: control inputs" + (" and actuator limits" if lim else ""))
    for j in range(s.p):
        a = ax[j][0]
        _first_last(a, m.tau, m.u[0, j], m.u[N - 1, j], N)
        _clip_peak(a, m.tau, np.stack([m.u[0, j], m.u[N - 1, j]]), s.input_units[j])
        if lim is not None:
            _limits(a, m.u[:, j], lim[0][j], lim[1][j], s.input_units[j])
        a.set_ylabel(unit_label(s.input_names[j], s.input_units[j]))
    ax[0][0].legend(loc="best")
    ax[-1][0].set_xlabel(_time_label(s))
    return fig


def _clip_peak(ax, tau, u, unit: str, ratio: float = 20.0) -> None:
    """A short peak (e.g. the first sample from rest) more than ``ratio`` times the bulk of ``u``: zoom on the bulk.

    The y range is set to the band of the 1st to 99th percentile (with a margin)
    and the peak is named in a note, so the rest of the signal stays readable.
    """
    lo, hi = np.percentile(u, [1.0, 99.0])
    bulk = max(hi - lo, abs(hi), abs(lo), 1e-300)
    peak_at = np.unravel_index(int(np.argmax(np.abs(u))), u.shape)
    peak = float(u[peak_at])
    if not np.isfinite(peak) or abs(peak) <= ratio * bulk:
        return
    pad = 0.1 * (hi - lo if hi > lo else bulk)
    ax.set_ylim(lo - pad, hi + pad)
    ax.text(0.99, 0.97, f"peak {peak:.4g}" + (f" {unit}" if unit else "") + f" at tau = {tau[peak_at[1]]:.3g}"
            " (out of view)", transform=ax.transAxes, ha="right", va="top", fontsize=7.5, color="0.3")


def _limits(ax, u, lo: float, up: float, unit: str) -> None:
    """Dashed lines at the finite limits; a limit far outside the signal is named in a note, not drawn in view."""
    span = max(float(np.max(np.abs(u))), 1e-12)
    off, label = [], "actuator limit"
    for v, what in ((lo, "lower"), (up, "upper")):
        if not np.isfinite(v):
            continue
        if abs(v) <= 5.0 * span:
            ax.axhline(v, color="C3", ls="--", lw=1.0, label=label)
            label = None
        else:
            off.append(f"{what} limit {v:.4g}" + (f" {unit}" if unit else ""))
    if off:
        ax.text(0.99, 0.03, "; ".join(off) + " (out of view)", transform=ax.transAxes, ha="right", va="bottom",
                fontsize=7.5, color="C3")


def _sampled(rep):
    """The sampled run of the compiled runtime against the continuous-time run: J per iteration, and u over the
    first and the last recorded cycle (the runtime's, held between samples) with the runtime's saturation."""
    sm, m, s = rep.sampled, rep.metrics, rep.design.system
    N = min(sm.iterations, rep.simulation.iterations)
    fig, ax = new_figure(1 + s.p, 1, 7.5, f"{rep.name}: the compiled runtime sampled at T_s = {sm.T_s:g} against the "
                      "continuous-time run", sharex=False)
    k = np.arange(N)
    a = ax[0][0]
    a.plot(k, m.J[:N], "-", color="0.4", label="continuous-time run")
    a.plot(k, sm.J[:N], ".", color=_FIRST, label="sampled runtime")
    a.set_ylabel("J")
    iteration_axis(a)
    a.legend(loc="best")
    tau = np.arange(sm.samples_per_cycle) * sm.T_s
    lo = [float(v) for v in np.atleast_1d(_config_value(sm.config["u_min"]))]
    hi = [float(v) for v in np.atleast_1d(_config_value(sm.config["u_max"]))]
    for j in range(s.p):
        a = ax[1 + j][0]
        a.plot(m.tau, m.u[0, j], "-", color="0.4", lw=1.0, label="continuous, iteration 0")
        a.plot(tau, sm.u_first[:, j], color=_FIRST, lw=1.2, drawstyle="steps-post", label="sampled, iteration 0")
        if sm.last_cycle > 0:
            a.plot(tau, sm.u_last[:, j], color=_LAST, lw=1.0, drawstyle="steps-post",
                   label=f"sampled, iteration {sm.last_cycle}")
        both = np.concatenate([sm.u_first[:, j], sm.u_last[:, j], m.u[0, j]])
        _limits(a, both, lo[j], hi[j], s.input_units[j])
        a.set_ylabel(unit_label(s.input_names[j], s.input_units[j]))
        a.set_xlabel(_time_label(s))
    ax[1][0].legend(loc="best", fontsize=7.5)
    return fig


def _mujoco(rep):
    """The MuJoCo run against the CasADi sampled run: J, its relative difference, one output and its difference.

    Differences below the round-off floor are drawn at it (their digits differ between CPUs).
    """
    from ..numbers import ROUNDOFF_FLOOR

    mj, s = rep.mujoco, rep.design.system
    K = mj.iterations
    k = np.arange(K)
    floor = ROUNDOFF_FLOOR
    fig, ax = new_figure(4, 1, 7.5, f"{rep.name}: the MuJoCo plant ({mj.setup.path}) against the CasADi sampled run, "
                      "the same compiled runtime", sharex=False)
    a = ax[0][0]
    a.plot(k, mj.J_casadi, "-", color="0.4", lw=2.2, label=f"CasADi sampled run ({casadi_plant(rep.scenario)})")
    a.plot(k, mj.J_mujoco, ".", color=_FIRST, label="MuJoCo run")
    a.set_ylabel("J")
    iteration_axis(a)
    a.legend(loc="best")
    b = ax[1][0]
    rel = mj.J_relative_difference
    b.semilogy(k, np.maximum(rel, floor), ".-", color=_FIRST, label="|J_MuJoCo - J_CasADi| / J_CasADi")
    b.axhline(mj.rtol, color="C3", ls="--", lw=1.0, label=f"tolerance {mj.rtol:g}")
    b.set_ylim(floor / 3, max(30 * mj.rtol, 3 * float(np.max(rel))))
    b.set_title(f"relative J difference (below {floor:g}: drawn at {floor:g})")
    b.set_ylabel("relative difference")
    iteration_axis(b)
    b.legend(loc="best", fontsize=7.5)
    tau = np.arange(mj.samples_per_cycle) * mj.T_s
    name = s.output_names[0]
    i = list(s.state_names).index(name) if name in s.state_names else 0
    nm, unit = s.state_names[i], s.state_units[i]
    c, d = ax[2][0], ax[3][0]
    c.plot(tau, mj.X_casadi_last[:, i], "-", color="0.4", lw=2.2, label=f"CasADi, iteration {K - 1}")
    c.plot(tau, mj.X_mujoco_last[:, i], "--", color=_FIRST, lw=1.2, label=f"MuJoCo, iteration {K - 1}")
    c.set_ylabel(unit_label(nm, unit))
    c.set_xlabel(_time_label(s))
    c.legend(loc="best")
    d.semilogy(tau, np.maximum(np.abs(mj.X_mujoco_last[:, i] - mj.X_casadi_last[:, i]), floor), color=_FIRST)
    d.set_ylim(floor / 3, None)
    d.set_title(f"|{nm} MuJoCo - {nm} CasADi|, iteration {K - 1} (below {floor:g}: drawn at {floor:g})")
    d.set_ylabel(unit_label("difference", unit))
    d.set_xlabel(_time_label(s))
    return fig


def _config_value(v):
    """A configuration entry of the JSON record back to numbers (``"inf"``/``"-inf"`` strings)."""
    return np.array([float(x) for x in v]) if isinstance(v, list) else float(v)


def _cost(rep):
    m, N = rep.metrics, rep.simulation.iterations
    k = np.arange(N)
    zoom = N >= 5
    fig, ax = new_figure(2 if zoom else 1, 1, 7.0, f"{rep.name}: cost J of each iteration", sharex=False)
    ax[0][0].plot(k, m.J, ".-")
    ax[0][0].set_title("all iterations")
    if zoom:
        start = max(1, N // 5)
        ax[1][0].plot(k[start:], m.J[start:], ".-")
        ax[1][0].set_title(f"zoom: iterations {start} to {N - 1}")
    for row in ax:
        iteration_axis(row[0])
        row[0].set_ylabel("J")
    return fig


def _estimates(rep):
    m, res = rep.metrics, rep.design
    N, npar = rep.simulation.iterations, m.delta_hat.shape[1]
    k = np.arange(N)
    labels, units = parameter_labels(res.controller, res.system.output_names, res.system.parameters), parameter_units(res)
    fig, ax = new_figure(npar, 1, 7.0, f"{rep.name}: estimates delta_hat against the true parameters")
    centres = estimate_centres(rep)
    for i in range(npar):
        a = ax[i][0]
        a.plot(k, m.delta_hat[:, i], ".-", color=_FIRST, label="estimate delta_hat")
        if centres is not None:
            a.plot(k, centres[0][:N, i], "x-", color=_SECOND, lw=0.9, label="its centre (dither removed)")
        a.plot(k, m.delta_true[:, i], "k--", lw=1.2, label="true (cycle mean)")
        a.set_ylabel(unit_label(labels[i], units[i]))
    ax[0][0].legend(loc="best")
    iteration_axis(ax[-1][0])
    return fig


def _convergence(rep):
    """Predicted (averaged map) and simulated estimate error per iteration, one figure."""
    an, m = rep.analysis, rep.metrics
    N = rep.simulation.iterations
    k = np.arange(N)
    fig, ax = new_figure(1, 1, 7.0, f"{rep.name}: estimate error, predicted and simulated")
    a = ax[0][0]
    a.semilogy(k, np.maximum(m.estimate_error, 1e-12), ".-", color=_FIRST, label="simulated |delta_hat - Delta|")
    ce = centre_errors(rep)
    if ce is not None:
        a.semilogy(k, np.maximum(ce[:N], 1e-12), "x-", color=_SECOND, lw=0.9,
                   label="simulated centre |th - Delta| (dither removed)")
    pred = np.asarray(an.prediction[:N], dtype=float)
    to = "the minimizer of J" if an.first.written()["minimizer"] is not None else "Delta (J flat: no minimizer fixed)"
    a.semilogy(np.arange(pred.size), np.maximum(pred, 1e-12), "k--", lw=1.2,
               label=f"predicted |e_k|, to {to} ({an.averaged.variant} averaged map)")
    a.legend(loc="best")
    a.set_ylabel("estimate error (Euclidean)")
    iteration_axis(a)
    return fig


def _margin_scale(ax, values) -> str:
    """Log scale where the margin is positive over more than a decade; else linear with the zero line."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size and np.min(v) > 0 and np.max(v) / np.min(v) >= 10.0:
        ax.set_yscale("log")
        return "log scale"
    ax.axhline(0.0, color="k", lw=0.9)
    return "0: dV/dt on the bound"


def _iss(rep):
    m, res = rep.metrics, rep.design
    N = rep.simulation.iterations
    k = np.arange(N)
    fig, ax = new_figure(2, 1, 7.5, f"{rep.name}: ISS certificate margin = bound - dV/dt\n"
                      f"bound on dV/dt: {res.controller.bound_text}", sharex=False)
    a, b = ax[0][0], ax[1][0]
    a.plot(k, m.iss_worst_per_iteration, ".-")
    how = _margin_scale(a, m.iss_worst_per_iteration)
    a.set_title(f"worst over each cycle ({how}; > 0: the certificate holds)")
    a.set_ylabel("min over tau of margin")
    iteration_axis(a)
    worst = int(np.argmin(m.iss_worst_per_iteration))
    b.plot(m.tau, m.iss_margin[worst], color=_FIRST)
    how = _margin_scale(b, m.iss_margin[worst])
    b.set_title(f"along iteration {worst}, the worst ({how})")
    b.set_ylabel("margin")
    b.set_xlabel(_time_label(res.system))
    return fig


def scenario_figures(rep) -> List[Tuple[str, object]]:
    """The figures of one scenario as ``(file name, matplotlib Figure)``, not yet saved (empty without iterations)."""
    import matplotlib

    m, res = rep.metrics, rep.design
    if rep.simulation.iterations == 0:
        return []
    tag = rep.name
    out = []
    with matplotlib.rc_context(RC):
        out.append((f"{tag}_tracking.png", _tracking(rep)))
        if max(res.linearization.relative_degree) > 1:
            out.append((f"{tag}_derivatives.png", _derivatives(rep)))
        if m.u is not None:
            out.append((f"{tag}_inputs.png", _inputs(rep)))
        out.append((f"{tag}_cost.png", _cost(rep)))
        if m.delta_hat.shape[1]:
            out.append((f"{tag}_estimates.png", _estimates(rep)))
        if m.iss_margin is not None and m.iss_margin.size:
            out.append((f"{tag}_iss.png", _iss(rep)))
        if getattr(rep, "analysis", None) is not None and rep.analysis.prediction is not None:
            out.append((f"{tag}_convergence.png", _convergence(rep)))
        sm = getattr(rep, "sampled", None)
        if sm is not None and sm.iterations and m.u is not None:
            out.append((f"{tag}_sampled.png", _sampled(rep)))
        mj = getattr(rep, "mujoco", None)
        if mj is not None and mj.iterations:
            out.append((f"{tag}_mujoco.png", _mujoco(rep)))
    return out


def _frozen_limits(fig) -> None:
    """Every axis limit rounded to 10 significant digits (of the span; of the value on a log axis) and set.

    The limits autoscaling takes from the data move with the data's last bits, and a tick at a limit is drawn
    or not by a comparison in the last bit: rounded, the same data to 10 digits give the same pixels.
    """
    for ax in fig.axes:
        for get, put, scale in ((ax.get_xlim, ax.set_xlim, ax.get_xscale()),
                                (ax.get_ylim, ax.set_ylim, ax.get_yscale())):
            lo, hi = get()
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo == hi:
                continue
            if scale == "log":
                new = tuple(float(f"{v:.9e}") for v in (lo, hi))
            else:
                q = 10.0 ** (math.floor(math.log10(abs(hi - lo))) - 9)
                new = tuple(float(round(v / q) * q) for v in (lo, hi))
            put(*new)


def write_figures(rep, folder: str) -> List[str]:
    """Save the figures of one scenario (PNG) into ``folder``; returns the file names."""
    import matplotlib

    names = []
    figs = scenario_figures(rep)
    with matplotlib.rc_context(RC):
        for name, fig in figs:
            _frozen_limits(fig)
            fig.savefig(os.path.join(folder, name), format="png", metadata={"Software": None})
            names.append(name)
    return names
