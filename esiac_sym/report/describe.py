"""Words for the design at hand: its control law, its switching term, each scenario's integrator, units.

Every sentence is built from the data (the :class:`~esiac_sym.synthesis.robust.Controller`,
the :class:`~esiac_sym.verify.simulate.IntegratorInfo`, the model's units), so a
Case 1 report never speaks of a sign term and a boundary-layer run on CVODES
never of a fixed step. Shared by :mod:`~esiac_sym.report.markdown` and
:mod:`~esiac_sym.report.figures`.
"""

from __future__ import annotations

from typing import List, Optional, Sequence

from ..verify.simulate import RK4_STABILITY, STEP_FRACTION
from ..numbers import fmt

__all__ = ["law_text", "switching_text", "has_switching", "exact_sign", "integration_lines", "integrator_short",
           "unit_label", "derivative_unit", "parameter_labels", "parameter_units", "casadi_plant"]

#: Cases whose robust term has a switching function (``sign`` or its boundary layer) of ``w = Bt' P z``.
_SWITCHED = ("state_dependent", "case2", "case3")


# -- the control law ------------------------------------------------------------------------------------------
def has_switching(controller) -> bool:
    """Does the robust term contain ``phi(w)`` (the exact ``sign`` or a boundary layer)?"""
    return controller.case in _SWITCHED and getattr(controller, "switches", True)


def exact_sign(controller) -> bool:
    """The robust term switches with the paper's exact ``sign`` (no derivative at 0)."""
    return has_switching(controller) and controller.switching.to_dict().get("kind") == "sign"


def _phi(controller) -> str:
    sw = controller.switching.to_dict()
    if sw.get("kind") == "sign":
        return "sign(w)"
    return f"{sw['kind']}(w / {fmt(sw['eps'])})"


def law_text(controller) -> str:
    """The robust law ``u_r`` of the design, e.g. ``u_r = -A^-1 (w + delta_hat)`` (with its equation)."""
    c = controller
    if c.case == "nominal":
        return "u = u_n = A^-1 (v_s - b) (eq. norm; no robust term, nothing estimated)"
    if c.case == "case1":
        law = "u_r = -A^-1 (w + delta_hat)"
    elif getattr(c, "law", "paper") == "certainty_equivalence":
        law = "u_r = -A^-1 (Delta_hat L + w ||L||^2)"
    elif c.case in ("state_dependent", "case2"):
        law = f"u_r = -A^-1 (w ||L||^2 + ||Delta_hat||_F ||L|| {_phi(c)})"
    elif c.case == "case3":
        law = f"u_r = -A^-1 (w ||Q||^2 + Delta_hat Q + ||Delta_hat||_F C1 {_phi(c)} + w C1^2)"
    else:
        law = "u_r"
    return f"u = u_n + u_r, {law}, w = Bt' P z ({c.equation})"


def switching_text(controller) -> str:
    """The switching term of the law in words: none, the exact sign, or a boundary layer with its eps."""
    c = controller
    if not has_switching(c):
        what = "the nominal law" if c.case == "nominal" else f"the law of {c.equation}"
        return f"none ({what} has no switching term)"
    sw = c.switching.to_dict()
    if sw.get("kind") == "sign":
        return "the exact sign(w) of the paper (0 at 0; chatters in sliding mode)"
    return (f"boundary layer {sw['kind']}(w / eps), eps = {fmt(sw['eps'])}, in place of the paper's sign(w) "
            f"(smooth; the ISS bound gains kappa eps = {fmt(sw['kappa'] * sw['eps'])})")


def _stiff_gain(controller) -> str:
    if controller.case == "case3":
        return "w (||Q||^2 + C1^2)"
    if controller.case in ("state_dependent", "case2"):
        return "w ||L||^2"
    return ""


# -- integration ----------------------------------------------------------------------------------------------
def _options_text(info) -> str:
    o = dict(info.options)
    if info.step is not None:
        return f"step {fmt(info.step)}"
    if "reltol" in o:
        return f"rtol {fmt(o['reltol'])}, atol {fmt(o.get('abstol'))}"
    return ""


_NAMES = {"implicit_sign": "the set-valued implicit step of the sign, extrapolated",
          "cvodes": "CVODES adaptive BDF with Newton iterations", "rk4": "fixed-step RK4",
          "rk45": "adaptive explicit Runge-Kutta 5(4)", "rosenbrock": "Rosenbrock (linearly implicit)",
          "collocation": "implicit Radau collocation on a fixed grid"}


def _implicit_sign_text(info, tu: str) -> str:
    o = dict(info.options)
    u = f" {tu}" if tu else ""
    h0 = f", graded from {fmt(o['h0'])}{u} at the cycle's start" if o.get("h0") else ""
    return (f"the set-valued implicit step of the sign (Acary and Brogliato 2010) with the stiff part linearly "
            f"implicit, extrapolated to order {o.get('order')} (macro-step {fmt(info.step)}{u}{h0}, "
            f"{o.get('steps_per_cycle')} macro-steps per cycle" + (", compiled to C" if info.jit else "") + ")")


def _integrator_long(rep) -> str:
    """``fixed-step RK4 (casadi 'erk', step 6.27e-05 s, compiled to C)``."""
    info = rep.simulation.integrator
    tu = rep.design.system.time_unit
    if info.method == "implicit_sign":
        return _implicit_sign_text(info, tu)
    opts = _options_text(info) + (f" {tu}" if info.step is not None and tu else "")
    return f"{_NAMES.get(info.method, info.method)} (casadi '{info.plugin}'" + (f", {opts}" if opts else "") + \
        (", compiled to C" if info.jit else "") + ")"


def integrator_short(rep) -> str:
    """``rk4 (casadi 'erk'), step 6.27e-05 s, compiled to C``: the integrator of one scenario in a line."""
    info = rep.simulation.integrator
    tu = rep.design.system.time_unit
    opts = _options_text(info)
    if info.step is not None and tu:
        opts += f" {tu}"
    if info.method == "implicit_sign":
        return f"implicit_sign (set-valued sign, order {dict(info.options).get('order')}), macro-{opts}" + \
            (", compiled to C" if info.jit else "")
    return f"{info.method} (casadi '{info.plugin}')" + (f", {opts}" if opts else "") + \
        (", compiled to C" if info.jit else "")


def _integration_sentence(rep) -> str:
    """Why this integrator, for this scenario's controller (without the scenario's name)."""
    info, c = rep.simulation.integrator, rep.design.controller
    spec = rep.scenario.integrator
    tu = rep.design.system.time_unit
    per_t = f" 1/{tu}" if tu else ""
    in_t = f" {tu}" if tu else ""
    auto = spec.method == "auto"
    smooth = not exact_sign(c)
    if smooth:
        loop = "the loop is smooth: " + ("the nominal law has no robust term" if c.case == "nominal" else
                                         f"{c.equation} has no switching term" if not has_switching(c) else
                                         f"{_phi(c)} replaces the sign")
    elif info.method == "implicit_sign":
        loop = (f"the robust term switches with the exact sign(w) of {c.equation}: treated as the set-valued Sgn(w), "
                "the step slides on w = 0 instead of chattering around it and converges to the Filippov solution "
                "(an adaptive step collapses once the loop slides; an explicit fixed step chatters and needs a step "
                "below the stability limit of the stiff loop)")
    else:
        loop = (f"the robust term switches with the exact sign(w) of {c.equation}, which has no derivative: once "
                "the loop slides, adaptive and implicit steps collapse")
    parts = [_integrator_long(rep), ("chosen automatically because " if auto else "set in the scenario; ") + loop]
    if info.rho:
        limit = RK4_STABILITY / info.rho
        gain = _stiff_gain(c)
        rho = (f"rho = {fmt(info.rho)}{per_t} is the largest spectral radius of the closed-loop Jacobian over x0 "
               "and the sampled domain" + (f" (the robust gain {gain} enters it)" if gain else ""))
        if info.method == "rk4" and info.step:
            dt = float(rep.simulation.tau[1] - rep.simulation.tau[0])
            if auto and spec.step is None and abs(info.step - STEP_FRACTION * limit) <= 1e-9 * limit:
                lim = (f"the step is {STEP_FRACTION:g} of the explicit stability limit 2.785 / rho = "
                       f"{fmt(limit)}{in_t}")
            elif auto and spec.step is None and abs(info.step - dt) <= 1e-12 * dt and info.step <= limit:
                lim = (f"the step is the sample interval, below {STEP_FRACTION:g} of the explicit stability limit "
                       f"2.785 / rho = {fmt(limit)}{in_t}")
            elif info.step <= limit:
                lim = f"the step is within the explicit stability limit 2.785 / rho = {fmt(limit)}{in_t}"
            else:
                lim = f"**the step exceeds the explicit stability limit 2.785 / rho = {fmt(limit)}{in_t}**"
            parts.append(f"{lim}; {rho}")
        else:
            parts.append(rho)
    return "; ".join(parts) + "."


def integration_lines(vr) -> List[str]:
    """The "Integration" section's text: one bullet per group of scenarios integrated for the same reason."""
    groups: dict = {}
    for rep in vr.scenarios:
        groups.setdefault(_integration_sentence(rep), []).append(rep.name)
    out = ["Each cycle is one call of a CasADi function (a `casadi.integrator`, or the set-valued step "
           "of `esiac_sym.verify.stiff`), built once per scenario; the integrator of each "
           "scenario follows from its controller.", ""]
    out += [f"- {', '.join(f'`{n}`' for n in names)}: {text}" for text, names in groups.items()]
    for rep in vr.scenarios:
        st = rep.stall
        if st:
            out.append(f"- stall probe of `{rep.name}` (one cycle by CVODES at the true parameters, where the loop "
                       f"slides): {st['outcome']}" + (f" ({st['message']})" if st.get("message") else "") + ".")
    return out


# -- units ----------------------------------------------------------------------------------------------------
def unit_label(name: str, unit: Optional[str]) -> str:
    """``"q1 [rad]"``, or ``"q1"`` when the unit is empty."""
    return f"{name} [{unit}]" if unit else name


def derivative_unit(unit: str, k: int, time_unit: str = "s") -> str:
    """The unit of the k-th time derivative: ``rad`` -> ``rad/s``, ``rad/s^2``; ``""`` -> ``1/s``."""
    if k == 0:
        return unit
    t = time_unit or ""
    if not t:
        return unit
    tk = t if k == 1 else f"{t}^{k}"
    if not unit:
        return f"1/{tk}"
    base = f"({unit})" if any(ch in unit for ch in " /*^") else unit
    return f"{base}/{tk}"


def derivative_name(name: str, k: int) -> str:
    return name + "'" * k if k <= 2 else f"{name}^({k})"


def casadi_plant(scenario) -> str:
    """What a MuJoCo scenario's CasADi runs integrate: ``design model``, or it carrying the plant's payload."""
    carried = getattr(getattr(scenario, "plant", None), "payload", None) is not None
    return "design model carrying the payload" if carried else "design model"


def parameter_labels(controller, output_names: Sequence[str], parameters=None) -> List[str]:
    """What each entry of ``delta_hat`` stands for: ``Delta_1 (q1)`` (vector, diagonal), ``Delta_12`` (full), the
    model's parameter names (``PhysicalParameters``, ``parameters`` the System's :class:`~esiac_sym.Parameters`)."""
    n, m = controller.n_params, len(output_names)
    st = controller.structure
    if st == "parameters" and parameters is not None:
        return list(parameters.names)
    if st in ("vector", "diagonal") and n == m:
        return [f"Delta_{i + 1} ({output_names[i]})" for i in range(n)]
    if st == "full" and n == m * m:
        return [f"Delta_{i // m + 1}{i % m + 1}" for i in range(n)]
    if st == "scalar":
        return ["Delta (scalar)"]
    return [f"Delta_{i + 1}" for i in range(n)]


def parameter_units(res) -> List[str]:
    """Units of the ``delta_hat`` entries when the model fixes them (Case 1: that of ``y_i^(r_i)``), else ``""``."""
    c, s = res.controller, res.system
    if c.case == "case1":
        rd = res.linearization.relative_degree
        return [derivative_unit(s.output_units[i], rd[i], s.time_unit) for i in range(c.n_params)]
    if c.case == "parameters" and s.parameters is not None:
        return list(s.parameters.units)
    return [""] * c.n_params
