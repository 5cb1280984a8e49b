"""Verification stage: a design as python-control objects (:func:`to_control`).

``to_control(result, which)`` hands the parts of a
:class:`~esiac_sym.synthesis.pipeline.DesignResult` to python-control (0.10),
each a ``control`` object whose signals carry the model's names:

* ``"plant"``: ``control.nlsys`` of eq. ``model``, ``xdot = f(x) + g(x) u``; with ``scenario=``
  the scenario's *true* plant, ``Delta f`` as the simulator integrates it;
* ``"controller"``: a static ``control.nlsys``, ``u = u_n + u_r`` (eqs. ``full``, ``norm``,
  ``case1``/``case2``/``case3``); ``"closed_loop"``: ``control.interconnect`` of the two by name;
* ``"mes"``: the MES as a discrete-time ``control.nlsys``, ``dt = t_f`` (eqs. ``esa``, ``esa_gen``);
* ``"error"``: the error dynamics and the gains as ``control.ss`` (:class:`ErrorDynamics`).

Signal names (``<y>`` an output name; :func:`signal_names` lists them for a design):

=================  ============================================================================
signal             names
=================  ============================================================================
plant state        ``system.state_names``
plant input        ``system.input_names`` (the controller's outputs)
plant output       ``system.output_names`` (``y = h(x)``), then every state whose name is not
                   already an output (a state named like an output must be that output,
                   ``h_i = x_j``): the controller feeds back the full state, so
                   ``interconnect`` connects it by name. ``outputs="y"``: ``y`` only.
estimate           ``delta_hat1 .. delta_hatN`` (N = ``controller.n_params``, the order of
                   ``delta_hat`` everywhere in the design)
reference          ``<y>_d, <y>_d_1, .., <y>_d_<r>``: ``y_d`` and its derivatives up to ``r``,
                   the layout of the stacked ``yd`` (``reference="input"`` only)
MES                input ``J``, outputs ``delta_hat1 ..``; states (``result.mes.initial_state``)
                   ``x1 ..`` (eqs. ``esa``, ``mes``), ``delta_hat1 ..`` (``esa_gen``),
                   ``theta, xi, J_f`` (filtered ES), ``theta, grad, H, Gamma, J_f`` (Newton ES)
error state        ``e_<y>, e_<y>_1, .., e_<y>_<r-1>`` (``z`` of eq. ``dyn_z``)
error inputs       ``v_<y>`` (chain input ``e^(r)``), ``delta_<y>`` (eq. ``delta``)
=================  ============================================================================

Time: python-control's ``t`` is the time in the cycle (``tau``; the reference restarts each cycle);
a scenario's ``Delta(t)`` with ``time="global"`` sees ``t0 + t``, ``t0 = k t_f`` the plant's parameter
``params={"t0": ...}`` (default 0). A scenario's true plant and ``x0`` are the simulator's
(:func:`~esiac_sym.verify.closed_loop.build_closed_loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Tuple

import casadi as ca
import numpy as np

from ..errors import DesignError, ModelError
from ..synthesis.gains import chain_matrices
from ..synthesis.pipeline import DesignResult
from ..verify.simulate import InPlaceFunction

__all__ = ["WHICH", "REFERENCE_MODES", "ErrorDynamics", "SignalNames", "to_control", "control_initial_state",
           "signal_names"]

#: The objects :func:`to_control` makes.
WHICH = ("plant", "controller", "closed_loop", "mes", "error")
#: Where the controller takes ``y_d`` from: evaluated from python-control's ``t``, or input signals.
REFERENCE_MODES = ("internal", "input")
_OUTPUTS = ("y+x", "y")
#: The tolerances of the continuous MES's per-cycle integration (those of the simulator).
_MES_CVODES = {"reltol": 1e-11, "abstol": 1e-13, "max_num_steps": 100000}


@dataclass(frozen=True)
class ErrorDynamics:
    """The error dynamics of the design as ``control.ss`` objects (``which="error"``).

    ``open_loop``: the integrator chains ``e_i^(r_i) = v_i`` stacked (eq. ``virtual`` in the
    tracking errors), ``(A0, Bt, I, 0)`` with ``A0 = diag(chain_matrices(r_i))``, ``Bt`` of eq.
    ``tildB``: what :func:`~esiac_sym.synthesis.gains.design_gains` places the poles of, per output.
    ``gains``: static, ``D = K`` (m x n, block row i holds ``K^i_1 .. K^i_{r_i}``) in
    python-control's negative-feedback convention ``v = -K e``
    (eq. ``feedback`` without the reference), so ``control.feedback(open_loop, gains)`` is
    ``closed_loop``. ``closed_loop``: ``(A0 - Bt K, Bt, I, 0) = (At, Bt, I, 0)`` of eqs. ``tildA``
    and ``dyn_z``, driven by ``delta`` (eq. ``delta``).

    Returned by :func:`to_control` with ``which="error"``.

    Parameters
    ----------
    open_loop : control.StateSpace
        The stacked integrator chains ``(A0, Bt, I, 0)``, inputs ``v_<y>``.
    gains : control.StateSpace
        The static gains, ``D = K``.
    closed_loop : control.StateSpace
        ``(At, Bt, I, 0)``, inputs ``delta_<y>``, states and outputs ``e_<y>, e_<y>_1, ..``.
    relative_degree : tuple of int
        ``(r_1, ..., r_m)``.
    K : tuple of tuple of float
        The gains of eq. ``feedback``, ``K[i] = (K^i_1, ..., K^i_{r_i})``.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> import control
    >>> err = es.to_control(res, "error")
    >>> err.K, err.closed_loop.A.tolist()
    (((4.0, 4.0),), [[0.0, 1.0], [-4.0, -4.0]])
    >>> control.poles(err.closed_loop).real.tolist()
    [-2.0, -2.0]
    """

    open_loop: Any = field(repr=False)
    gains: Any = field(repr=False)
    closed_loop: Any = field(repr=False)
    relative_degree: Tuple[int, ...]
    K: Tuple[Tuple[float, ...], ...]

    def to_dict(self) -> dict:
        ol, cl = self.open_loop, self.closed_loop
        return {"relative_degree": list(self.relative_degree), "K": [list(k) for k in self.K],
                "states": ol.state_labels,
                "A0": np.asarray(ol.A).tolist(), "Bt": np.asarray(ol.B).tolist(), "At": np.asarray(cl.A).tolist()}


class _Eval(InPlaceFunction):
    """The simulator's in-place evaluator, called with the arguments and returning copies of the results."""

    def __call__(self, *args) -> Tuple[np.ndarray, ...]:
        for a, v in zip(self.ins, args):
            a[:] = np.asarray(v, dtype=float).ravel()
        super().__call__()
        return tuple(o.copy() for o in self.outs)


# -- names ------------------------------------------------------------------------------------------------------

def _check_labels(groups) -> None:
    """Every signal name usable by python-control and unique across the groups that share one namespace."""
    seen = {}
    for what, names in groups:
        for nm in names:
            if "." in nm or nm.startswith("-") or "[" in nm or "]" in nm:
                raise ModelError(f"{what} {nm!r} cannot name a python-control signal ('.' separates system and "
                                 "signal, a leading '-' negates it, [..] indexes it): rename it in the System")
            if nm in seen and seen[nm] != what:
                raise ModelError(f"{what} {nm!r} is also a {seen[nm]}: python-control connects signals by name, "
                                 "so the names must differ; rename one in the System")
            seen[nm] = what


@dataclass(frozen=True)
class SignalNames:
    """The signal names :func:`to_control` gives a design (see the module docstring), by role.

    ``outputs`` are the model's ``y``; ``plant_outputs`` the plant's outputs, ``y`` then
    ``extra_outputs`` (the states that are not outputs); ``reference`` ``<y>_d, <y>_d_1, ..``;
    ``error`` ``e_<y>, e_<y>_1, ..``; ``virtual`` ``v_<y>``; ``delta`` ``delta_<y>``.
    """

    states: Tuple[str, ...]
    inputs: Tuple[str, ...]
    outputs: Tuple[str, ...]
    extra_outputs: Tuple[str, ...]
    delta_hat: Tuple[str, ...]
    reference: Tuple[str, ...]
    error: Tuple[str, ...]
    virtual: Tuple[str, ...]
    delta: Tuple[str, ...]

    @property
    def plant_outputs(self) -> Tuple[str, ...]:
        return self.outputs + self.extra_outputs

    def to_dict(self) -> dict:
        return {k: list(v) for k, v in self.__dict__.items()}


def signal_names(result: DesignResult) -> SignalNames:
    """The names of every signal :func:`to_control` makes for ``result`` (:class:`SignalNames`)."""
    s, rd = result.system, result.linearization.relative_degree
    ys = s.output_names
    return SignalNames(
        states=tuple(s.state_names), inputs=tuple(s.input_names), outputs=tuple(ys),
        extra_outputs=tuple(nm for nm in s.state_names if nm not in ys),
        delta_hat=tuple(f"delta_hat{i + 1}" for i in range(result.controller.n_params)),
        reference=tuple(f"{y}_d" + (f"_{k}" if k else "") for y, r in zip(ys, rd) for k in range(r + 1)),
        error=tuple(f"e_{y}" + (f"_{k}" if k else "") for y, r in zip(ys, rd) for k in range(r)),
        virtual=tuple(f"v_{y}" for y in ys), delta=tuple(f"delta_{y}" for y in ys))


def _check_state_outputs(system) -> None:
    """An output named like a state must be that state (``h_i = x_j``): the plant outputs both under one name."""
    for j, nm in enumerate(system.state_names):
        if nm in system.output_names:
            i = system.output_names.index(nm)
            if not ca.is_equal(system.h[i], system.x[j]):
                raise ModelError(f"output {nm!r} is named like state {nm!r} but h_{i + 1} = {system.h[i]} is not "
                                 "that state: the plant outputs y and the state by name; rename one in the System "
                                 "(or outputs='y')")


# -- the scenario's true plant (the rules of verify.closed_loop) -------------------------------------------------

#: The Design fields each object depends on: a scenario's variant that changes one needs the variant's design.
_USES = {"plant": ("uncertainty", "linearization", "allow_internal_dynamics"),
         "x0": ("reference", "linearization", "allow_internal_dynamics"),
         "controller": ("uncertainty", "switching", "gains", "reference", "linearization", "allow_internal_dynamics"),
         "mes": ("mes", "t_f", "uncertainty"), "error": ("gains", "linearization", "allow_internal_dynamics")}
_USES["closed_loop"] = _USES["plant"] + _USES["controller"]


def _plant_part(unc) -> str:
    """What of an uncertainty spec the true plant uses (its case, structure, ``L``, ``Q``; not the law)."""
    return repr([getattr(unc, k, None) for k in ("case", "structure", "n_params", "L", "Q")])


def _scenario(result: DesignResult, scenario, which: str):
    """The scenario (an es.Scenario of the design, or its name); its variant must not change what ``which`` uses."""
    if scenario is None:
        return None
    if isinstance(scenario, str):
        known = {s.name: s for s in result.spec.scenarios}
        if scenario not in known:
            raise DesignError(f"scenario {scenario!r} is not a scenario of the design (its scenarios: "
                              f"{', '.join(known) or 'none'})")
        scenario = known[scenario]
    if type(scenario).__name__ != "Scenario":
        raise DesignError(f"scenario must be an es.Scenario or the name of one of the design's, got "
                          f"{type(scenario).__name__}")
    variant = scenario.variant or {}
    for key in sorted(k for k in variant if k in _USES[which]):
        mine = getattr(result.spec, key, None)
        same = _plant_part(mine) == _plant_part(variant[key]) if key == "uncertainty" and which in ("plant", "x0") \
            else repr(mine) == repr(variant[key])
        if not same:
            raise DesignError(f"scenario {scenario.name} runs a variant of the design ({', '.join(sorted(variant))}) "
                              f"whose {key} the {'initial state' if which == 'x0' else which} depends on: pass the "
                              "variant's design as result, es.design(system, dataclasses.replace(design, "
                              "**scenario.variant))")
    return scenario


def _closed_loop(result: DesignResult, scenario):
    """The simulator's closed loop of ``scenario`` (its true plant and ``x0``); a MuJoCo plant is refused."""
    from ..verify.closed_loop import build_closed_loop
    from ..verify.plants.mujoco import MuJoCoPlant

    if isinstance(getattr(scenario, "plant", None), MuJoCoPlant):
        raise DesignError(f"scenario {scenario.name}: its plant is a MuJoCo model, which python-control cannot step; "
                          "for the design model with the scenario's uncertainty give dataclasses.replace(scenario, "
                          "plant=None)")
    return build_closed_loop(result, scenario)


def control_initial_state(result: DesignResult, which: str = "mes", scenario=None) -> np.ndarray:
    """The initial state ``X0`` to give ``control.input_output_response`` for a :func:`to_control` object.

    Parameters
    ----------
    result : DesignResult
        ``es.design(system, design)``, as given to :func:`to_control`.
    which : {"mes", "plant", "closed_loop"}
        ``"mes"``: ``result.mes.initial_state``. ``"plant"``/``"closed_loop"``: the scenario's ``x0``;
        for ``x0="reference"`` the state with ``xi(x0) = [y_d(0), .., y_d^(r-1)(0)]``, found as the
        simulator finds it.
    scenario : Scenario or str
        Required for the plant and the closed loop.

    Returns
    -------
    numpy.ndarray
        The initial state, in the order of the object's ``state_labels``.

    Raises
    ------
    DesignError
        No MES, no scenario for the plant, or no state on the reference, or an
        unknown ``which``.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> es.control_initial_state(res, "closed_loop", scenario="unknown_load").tolist()  # on y_d = sin t
    [0.0, 1.0]
    >>> es.control_initial_state(res).tolist()  # the MES
    [0.0]
    """
    if which == "mes":
        return np.array(_mes_states(result)[0].initial_state, dtype=float)
    if which not in ("plant", "closed_loop"):
        raise DesignError(f"control_initial_state: which must be 'mes', 'plant' or 'closed_loop', got {which!r}")
    sc = _scenario(result, scenario, "x0")
    if sc is None:
        raise DesignError("the plant's initial state is a scenario's x0: give scenario= (an es.Scenario or its name)")
    return np.array(_closed_loop(result, sc).x0, dtype=float)


# -- the objects --------------------------------------------------------------------------------------------------

def _plant(result: DesignResult, scenario, outputs: str, names: SignalNames):
    import control

    system = result.system
    x, t, t0 = system.x, ca.SX.sym("t"), ca.SX.sym("t0")
    u = ca.SX.sym("u", system.p)
    if scenario is None:
        xdot = system.f + ca.mtimes(system.g, u)
    else:  # the simulator's plant(x, u, tau, t0): the true plant and uncertainty of the scenario
        xdot = _closed_loop(result, scenario).plant(x, u, t, t0)
    rhs = _Eval(ca.Function("plant", [t, x, u, t0], [xdot], ["t", "x", "u", "t0"], ["xdot"]))
    h = _Eval(ca.Function("output", [x], [system.h], ["x"], ["y"]))
    extra = [system.state_names.index(nm) for nm in names.extra_outputs] if outputs == "y+x" else []
    labels = list(names.plant_outputs) if outputs == "y+x" else list(names.outputs)

    def update(t, xv, uv, params):
        return rhs(t, xv, uv, params.get("t0", 0.0))[0]

    def output(t, xv, uv, params):
        return np.concatenate([h(xv)[0], np.asarray(xv, dtype=float)[extra]])

    return control.nlsys(update, output, states=list(system.state_names), inputs=list(system.input_names),
                         outputs=labels, name=system.name, params={"t0": 0.0}, dt=0)


def _controller(result: DesignResult, reference: str, names: SignalNames):
    import control

    system, c = result.system, result.controller
    x, t = system.x, ca.SX.sym("t")
    dh = ca.SX.sym("delta_hat", c.n_params)
    if reference == "internal":
        fn = _Eval(ca.Function("controller", [t, x, dh], [c.controller(x, result.reference.generator(t), dh)],
                               ["t", "x", "delta_hat"], ["u"]))
        ins = list(names.states + names.delta_hat)
    else:
        yd = ca.SX.sym("yd", result.reference.size)
        fn = _Eval(ca.Function("controller", [t, x, yd, dh], [c.controller(x, yd, dh)],
                               ["t", "x", "yd", "delta_hat"], ["u"]))
        ins = list(names.states + names.delta_hat + names.reference)
    n, npar = system.n, c.n_params

    def output(t, xv, uv, params):
        uv = np.asarray(uv, dtype=float)
        if reference == "internal":
            return fn(t, uv[:n], uv[n:n + npar])[0]
        return fn(t, uv[:n], uv[n + npar:], uv[n:n + npar])[0]

    return control.nlsys(None, output, inputs=ins, outputs=list(system.input_names), name=f"{system.name}_controller",
                         dt=0)


def _mes_states(result: DesignResult):
    """``(mes, states)``: the design's MES and the names of its state."""
    mes = result.mes
    if mes is None:
        raise DesignError("the design has no MES estimator (Design.uncertainty=None or Design.mes=None): nothing "
                          "for which='mes'")
    n, v = mes.n_params, mes.variant
    idx = [str(i + 1) for i in range(n)]
    if v in ("esa_gen_discrete", "esa_gen"):
        return mes, [f"delta_hat{i}" for i in idx]
    if v in ("esa", "mes"):
        return mes, [f"x{i}" for i in idx]  # x_i of eqs. esa and mes
    if v not in ("filtered_es", "newton_es"):
        raise DesignError(f"to_control knows the MES variants mes, esa_gen, esa, esa_gen_discrete, filtered_es and "
                          f"newton_es, not {v!r}")
    if v == "filtered_es":
        return mes, [f"theta{i}" for i in idx] + [f"xi{i}" for i in idx] + ["J_f"]
    pairs = [(i + 1, j + 1) for j in range(n) for i in range(n)]  # column-major
    return mes, [f"theta{i}" for i in idx] + [f"grad{i}" for i in idx] + [f"H{i}_{j}" for i, j in pairs] + \
        [f"Gamma{i}_{j}" for i, j in pairs] + ["J_f"]


def _estimate(mes) -> ca.Function:
    """``(k, state) -> D^(k)`` for k >= 1: the expression the step of iteration k - 1 ends with, on its new state.

    Eq. ``esa``: ``P(x + a sin(w t_f (k - 1) - pi/2))``; the discrete eq. ``esa_gen``: the state; the
    filtered and Newton ES: ``P(theta + a sin(w t_f k))`` (the module docstring of
    :mod:`esiac_sym.synthesis.estimator.mes`), written as
    :func:`~esiac_sym.synthesis.estimator.mes.build_mes` writes them.
    """
    k, s, v = ca.SX.sym("k"), ca.SX.sym("state", len(mes.initial_state)), mes.variant
    if v == "esa_gen_discrete":
        return ca.Function("estimate", [k, s], [s], ["k", "state"], ["delta_hat"])
    av, wv, t_f, j = ca.DM(mes.param("a")), ca.DM(mes.param("omega")), mes.t_f, k - 1  # j: the step's index

    def P(e):
        if mes.bounds is None:
            return e
        lo, hi = (np.asarray(b, dtype=float) for b in mes.bounds)
        return ca.fmin(ca.fmax(e, ca.DM(lo)), ca.DM(hi))

    d = P(s + av * ca.sin(wv * t_f * j - math.pi / 2)) if v == "esa" else \
        P(s[:mes.n_params] + av * ca.sin(wv * t_f * (j + 1)))
    return ca.Function("estimate", [k, s], [d], ["k", "state"], ["delta_hat"])


def _mes(result: DesignResult, names: SignalNames):
    import control

    mes, states = _mes_states(result)
    t_f, ns, d0 = float(result.cost.t_f), len(mes.initial_state), np.array(mes.initial_delta_hat, dtype=float)
    if mes.kind == "discrete":  # the step of iteration k: its new state; D^(k) from that state (D^(0) = delta0)
        step, est = _Eval(mes.step), _Eval(_estimate(mes))

        def update(t, s, J, params):
            return step(float(round(t / t_f)), J[0], s)[0]

        def output(t, s, J, params):
            k = round(t / t_f)
            return d0.copy() if k == 0 else est(float(k), s)[0]
    else:  # sampled as the simulator does: the state integrated over the cycle with J held, D^ = output(k t_f)
        s, t, Jp, t0 = ca.SX.sym("s", ns), ca.SX.sym("t"), ca.SX.sym("J"), ca.SX.sym("t0")
        dae = {"x": s, "p": ca.vertcat(Jp, t0), "t": t, "ode": mes.rhs(t0 + t, s, Jp)}
        cycle = ca.integrator("mes", "cvodes", dae, 0.0, t_f, dict(_MES_CVODES))
        out = _Eval(mes.output)

        def update(t, sv, J, params):
            k = float(round(t / t_f))
            return np.array(cycle(x0=np.asarray(sv, dtype=float), p=[float(J[0]), k * t_f])["xf"]).ravel()

        def output(t, sv, J, params):
            return out(round(t / t_f) * t_f, sv)[0]

    return control.nlsys(update, output, states=states, inputs=["J"], outputs=list(names.delta_hat),
                         name=f"{result.system.name}_mes", dt=t_f)


def _error(result: DesignResult, names: SignalNames) -> ErrorDynamics:
    import control

    rd = tuple(int(r) for r in result.linearization.relative_degree)
    n, m = sum(rd), len(rd)
    A0, Bt, K = np.zeros((n, n)), np.zeros((n, m)), np.zeros((m, n))
    off = 0
    for i, r in enumerate(rd):
        Ai, Bi = chain_matrices(r)
        A0[off:off + r, off:off + r], Bt[off:off + r, i:i + 1] = Ai, Bi
        K[i, off:off + r] = result.gains.K[i]
        off += r
    e, I, Z = list(names.error), np.eye(n), np.zeros((n, m))
    ol = control.ss(A0, Bt, I, Z, states=e, inputs=list(names.virtual), outputs=e, name=f"{result.system.name}_chains")
    gains = control.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((m, 0)), K, inputs=e, outputs=list(names.virtual),
                       name=f"{result.system.name}_gains")
    cl = control.ss(A0 - Bt @ K, Bt, I, Z, states=e, inputs=list(names.delta), outputs=e,
                    name=f"{result.system.name}_error")
    return ErrorDynamics(open_loop=ol, gains=gains, closed_loop=cl, relative_degree=rd, K=tuple(result.gains.K))


def to_control(result: DesignResult, which: str, scenario=None, *, reference: Optional[str] = None,
               outputs: str = "y+x"):
    """The design as a python-control object (see the module docstring for the signal names).

    Parameters
    ----------
    result : DesignResult
        ``es.design(system, design)``.
    which : {"plant", "controller", "closed_loop", "mes", "error"}
        ``"plant"``: ``control.nlsys`` of eq. ``model``. ``"controller"``: static ``control.nlsys``,
        ``u = u_n + u_r`` (eq. ``full``: eq. ``norm`` and the robust term of eq. ``case1``, ``case2``
        or ``case3``, the switching as designed). ``"closed_loop"``: ``control.interconnect`` of both
        by name; inputs ``delta_hat1 ..`` (and the reference signals), outputs ``y`` and ``u``.
        ``"mes"``: discrete ``control.nlsys``, ``dt = t_f``, input ``J`` of iteration k, output the
        estimate iteration k runs with; the update is the design's step (eqs. ``esa``, ``esa_gen``)
        at ``k = t / t_f``; a continuous MES (eqs. ``mes``, ``esa_gen``) is sampled as the simulator
        samples it: its state integrated over a cycle with ``J`` held (CVODES), ``delta_hat =
        output(k t_f)``; ``X0 = result.mes.initial_state``. ``"error"``: :class:`ErrorDynamics`.
    scenario : Scenario or str, optional
        ``"plant"`` and ``"closed_loop"``: the scenario's true plant (its ``plant``, ``delta``,
        ``delta_b``, ``delta_f``, ``eta``, ``time``), as the simulator integrates it; parameter ``t0`` is the
        cycle's start for ``time="global"``. Any ``which``: a scenario whose ``variant`` changes what
        the object depends on (e.g. ``switching`` for the controller) needs the variant's design.
    reference : {"internal", "input"}, optional
        ``"controller"`` and ``"closed_loop"``. ``"internal"`` (default for ``Reference.symbolic``):
        ``y_d(t)`` and its derivatives evaluated at python-control's ``t``; ``"input"`` (the only
        choice, and the default, for ``Reference.runtime()``): input signals.
    outputs : {"y+x", "y"}
        ``"plant"``: ``y`` then the states not already outputs (default, what the controller needs),
        or ``y = h(x)`` only.

    Returns
    -------
    control.NonlinearIOSystem, control.InterconnectedSystem or ErrorDynamics
        The object ``which`` names, its signals named as the module docstring says.

    Raises
    ------
    DesignError
        An unknown ``which``, ``reference`` or ``outputs``; no MES; a scenario that does not fit.
    ModelError
        A name python-control cannot use, or one name for two signals.
    TypeError
        ``result`` is not a DesignResult, or an option given for a ``which`` it does not apply to.

    Notes
    -----
    A law with the exact ``sign`` (eq. ``case2``, ``case3`` with ``es.Sign()``) is discontinuous:
    in sliding mode the adaptive steps of SciPy's integrators collapse (LSODA, DOP853 and RK45 did not
    get through 0.1 s of the state-dependent example's cycle in 200 s), where the simulator computes
    the Filippov solution; simulate a smooth law (``es.BoundaryLayer``) in python-control.

    Examples
    --------
    For the manipulator of ``examples/manipulator_time_varying.py`` (loaded with
    :func:`esiac_sym.load_model_file` and designed), ``es.to_control(res, "closed_loop",
    scenario="paper")`` has inputs ``['delta_hat1', 'delta_hat2']`` and outputs
    ``['q1', 'q2', 'tau1', 'tau2']``. README's pendulum, its signals named by default:

    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> import control, numpy as np
    >>> cl = es.to_control(res, "closed_loop", scenario="unknown_load")
    >>> cl.input_labels, cl.output_labels, cl.state_labels
    (['delta_hat1'], ['y1', 'u1'], ['x1', 'x2'])

    With the estimate at the true ``Delta = 2`` the loop tracks ``y_d = sin t`` from the reference:

    >>> T = np.linspace(0.0, 4.0, 81)
    >>> resp = control.input_output_response(cl, T, U=np.full((1, T.size), 2.0),
    ...                                      X0=es.control_initial_state(res, "closed_loop", "unknown_load"))
    >>> bool(np.max(np.abs(resp.outputs[0] - np.sin(T))) < 1e-3)
    True
    """
    if not isinstance(result, DesignResult):
        raise TypeError(f"to_control needs an esiac_sym DesignResult (es.design(system, design)), got "
                        f"{type(result).__name__}")
    if not isinstance(which, str) or which not in WHICH:
        raise DesignError(f"which must be one of {', '.join(repr(w) for w in WHICH)}, got {which!r}")
    if outputs not in _OUTPUTS:
        raise DesignError(f"outputs must be 'y+x' (y, then the state) or 'y' (y = h(x) only), got {outputs!r}")
    if outputs != "y+x" and which != "plant":
        raise TypeError(f"outputs= applies to which='plant' only, not {which!r}")
    if reference is not None and which not in ("controller", "closed_loop"):
        raise TypeError(f"reference= applies to which='controller' and 'closed_loop' only, not {which!r}")
    sc = _scenario(result, scenario, which)
    names = signal_names(result)
    if which == "error":
        return _error(result, names)
    if which == "mes":
        return _mes(result, names)
    symbolic = result.reference.generator is not None
    if reference is None:
        reference = "internal" if symbolic else "input"
    if reference not in REFERENCE_MODES:
        raise DesignError(f"reference must be 'internal' (y_d(t) in the controller) or 'input' (signals "
                          f"{', '.join(names.reference[:2])}, ...), got {reference!r}")
    if reference == "internal" and not symbolic:
        raise DesignError("reference='internal' needs Reference.symbolic(t, yd); the design's reference is given at "
                          f"run time, so y_d is the input signals {', '.join(names.reference)} (reference='input')")
    refs = list(names.reference) if reference == "input" and which != "plant" else []
    groups = [("state name", names.states), ("input name", names.inputs)]
    if which != "controller":
        if outputs == "y+x":
            _check_state_outputs(result.system)
        groups.append(("output name", [o for o in names.outputs if o not in names.states]))
    if which != "plant":
        groups += [("estimate", names.delta_hat), ("reference signal", refs)]
    _check_labels(groups)
    if which == "plant":
        return _plant(result, sc, outputs, names)
    ctrl = _controller(result, reference, names)
    if which == "controller":
        return ctrl
    import control

    plant = _plant(result, sc, "y+x", names)
    return control.interconnect([plant, ctrl], inputs=list(names.delta_hat) + refs,
                                outputs=list(names.outputs + names.inputs), states=list(names.states),
                                name=f"{result.system.name}_closed_loop")
