"""Design stage, step 3a: the nominal controller and the robust ISS controllers of the paper.

``u = u_n + u_r`` (eq. ``full``) with ``u_n = A^{-1} (v_s - b)`` (eq. ``norm``,
``v_s`` from eq. ``feedback``) and ``u_r`` for the uncertainty at hand:

====================  ===============  ==================================================
spec                  paper            ``u_r`` (``w = Bt' P z``)
====================  ===============  ==================================================
:class:`StateDependent`  Sec. 3, eq. case2  ``-A^{-1} (w ||L||^2 + ||D^|| ||L|| sign(w))``
:class:`Case1`        Sec. 4, eq. case1  ``-A^{-1} (w + D^)``
:class:`Case2`        Sec. 4, eq. case2  as Sec. 3, ``Delta(t)`` time-varying
:class:`Case3`        Sec. 4, eq. case3  ``-A^{-1} (w ||Q||^2 + D^ Q + ||D^|| C1 sign(w) + w C1^2)``
====================  ===============  ==================================================

Beyond the paper, ``StateDependent``/``Case2`` with ``law="certainty_equivalence"``:
``u_r = -A^{-1} (D^ L + w ||L||^2)`` (see the last section).

Norms: vectors use the Euclidean norm; matrices (``Delta``, ``L``) the
Frobenius norm. The Frobenius norm bounds the induced 2-norm from above, so
``||Delta b|| <= ||Delta||_2 ||L|| <= ||Delta||_F ||L||`` and the proofs hold
unchanged; it is also a plain square root of a sum of squares in C.

``A^{-1}`` is the inverse when p = m and the right inverse ``A' (A A')^{-1}``
when p > m; it is applied by solving a linear system, never by forming the
inverse. For a system with a mechanical form (``g = gB M^{-1}``, see
:meth:`esiac_sym.System.mechanical`) and p = m it is ``M Abar^{-1}``: the
manipulator's law becomes the computed-torque form ``u = H (v_s - rho) + C q' + G``
with no inverse of ``H`` anywhere. ``sign`` is the paper's (0 at 0). :class:`BoundaryLayer` replaces it
by ``tanh(s/eps)`` or ``sat(s/eps)``: no chattering and smooth for adaptive
integrators, at the price of an ultimate bound: ``dV/dt`` gains at most
``2 ||D^|| ||L|| m kappa eps`` (Sec. 3, Case 2) or ``2 ||D^|| C1 m kappa eps``
(Case 3), with ``kappa = max_s (|s| - s phi(s/eps)) / eps`` = 0.2785 (tanh)
or 0.25 (sat).

The ISS bounds on ``dV/dt`` (eq. ``general``) that the theorems' proofs give:
``-|z|^2 + |e_D|^2 / 2`` for Sec. 3, Case 1 and Case 2, and (our derivation,
the paper omits it) ``-|z|^2 + |e_D|^2`` for Case 3 when ``|eta(t)| <= C1``.

Certainty equivalence (not the paper's law)
-------------------------------------------
``StateDependent(L, structure, law="certainty_equivalence")`` (and ``Case2``
alike) is an option beyond the paper, for a *known* structure
``Delta b = Delta L(xi)`` with ``L`` m x 1 and ``Delta = Delta^(theta)`` of
the chosen structure. Eq. ``case2`` uses ``Delta^`` only through
``||Delta^||_F``, so the cost ``J`` cannot tell the entries apart (issue 12);
this law compensates the estimated term itself and keeps the robust damping::

    u_r = -A^{-1} (D^ L + w ||L||^2),   w = Bt' P z,

smooth (no ``sign``, no chattering, no boundary layer: a ``switching`` given
with it is accepted and unused). ISS bound, with ``e = Delta - D^``: eq.
``delta`` gives ``delta = Delta L - D^ L - w ||L||^2 = e L - w ||L||^2``, so
eq. ``general`` reads::

    dV/dt = -|z|^2 + 2 w' (e L) - 2 |w|^2 ||L||^2
          <= -|z|^2 + 2 |w| ||e||_2 ||L|| - 2 |w|^2 ||L||^2        (Cauchy-Schwarz)
          <= -|z|^2 + 2 a ||e||_F - 2 a^2,   a = |w| ||L||           (||e||_2 <= ||e||_F)
          =  -|z|^2 + ||e||_F^2 / 2 - 2 (a - ||e||_F / 2)^2
          <= -|z|^2 + ||e||_F^2 / 2,

the same bound as eq. ``case2``'s: ISS from ``e_Delta`` to ``z`` by the
argument of Theorem ``case2``. It is reached (equality) where ``e L`` is
parallel to ``w``, ``||e L|| = ||e||_F ||L||`` (e.g. ``e`` of rank one acting
along ``L``) and ``|w| ||L|| = ||e||_F / 2``. Unlike eq. ``case2`` the law
needs ``Delta b = Delta L`` exactly, not only the bound of eq. ``upb``; at
``D^ = Delta`` the uncertainty is cancelled and ``dV/dt = -|z|^2 -
2 |w|^2 ||L||^2``: a cycle started on the reference (``z(0) = 0``) stays
there, so ``J = 0``, its smallest value, at the true ``Delta``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Tuple, Union

import casadi as ca

from ..errors import DesignError, ModelError
from ..model.expressions import as_sx, check_count, check_expression, check_number
from .gains import Gains
from .lie import Linearization
from .lyapunov import Certificate
from .reference import ReferenceModel

__all__ = [
    "Sign", "BoundaryLayer", "Switching",
    "StateDependent", "Case1", "Case2", "Case3", "PhysicalParameters", "Uncertainty",
    "Controller", "build_controller", "structure_matrix", "fro",
    "KAPPA_TANH", "KAPPA_SAT", "LAWS",
]

#: ``max_s (|s| - s tanh(s))``, reached at s = 0.6392: the tanh boundary layer's loss per unit eps.
KAPPA_TANH = 0.27846454276107374
#: ``max_s (|s| - s sat(s))`` = 1/4 at s = 1/2.
KAPPA_SAT = 0.25
#: The robust laws of :class:`StateDependent`/:class:`Case2`: eq. ``case2`` and certainty equivalence.
LAWS = ("paper", "certainty_equivalence")
#: How the certainty-equivalence law is labelled wherever the law is named (summary, design.json, C comments).
_CE_LABEL = "certainty equivalence (not the paper's law)"


@dataclass(frozen=True)
class Sign:
    """The paper's exact ``sign`` (0 at 0): ISS as proved, but chattering.

    The default ``switching`` of :class:`esiac_sym.Design` and of
    :func:`build_controller`; it takes no parameters.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.Sign().to_dict()
    {'kind': 'sign'}
    """

    def to_dict(self) -> dict:
        return {"kind": "sign"}

    @property
    def kappa_eps(self) -> float:
        return 0.0

    def apply(self, s: ca.SX) -> ca.SX:
        return ca.sign(s)


@dataclass(frozen=True)
class BoundaryLayer:
    """Smooth replacement of ``sign``: ``tanh(s/eps)`` (``kind="tanh"``) or ``sat(s/eps)`` (``"sat"``).

    An improvement over the paper, not the paper's law: see the module docstring
    for the bound it costs.

    Parameters
    ----------
    eps : float
        Width of the boundary layer, a positive number: ``dV/dt`` gains at most
        ``2 ||D^|| ||L|| m kappa eps`` (Sec. 3, Case 2) or ``2 ||D^|| C1 m kappa eps`` (Case 3).
    kind : {"tanh", "sat"}
        ``tanh(s/eps)`` (default, ``kappa`` = :data:`KAPPA_TANH`) or
        ``sat(s/eps)`` (``kappa`` = :data:`KAPPA_SAT`).

    Raises
    ------
    DesignError
        An unknown ``kind`` or an ``eps`` that is not a positive number.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.BoundaryLayer(0.01, kind="sat").to_dict()
    {'kind': 'sat', 'eps': 0.01, 'kappa': 0.25}
    """

    eps: float
    kind: str = "tanh"

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in ("tanh", "sat"):
            raise DesignError(f"BoundaryLayer kind must be 'tanh' or 'sat', got {self.kind!r}")
        object.__setattr__(self, "eps", check_number(self.eps, "BoundaryLayer eps", DesignError, above=0))

    @property
    def kappa_eps(self) -> float:
        return (KAPPA_TANH if self.kind == "tanh" else KAPPA_SAT) * float(self.eps)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "eps": float(self.eps), "kappa": self.kappa_eps / float(self.eps)}

    def apply(self, s: ca.SX) -> ca.SX:
        if self.kind == "tanh":
            return ca.tanh(s / self.eps)
        return ca.fmin(1, ca.fmax(-1, s / self.eps))


Switching = Union[Sign, BoundaryLayer]

_STRUCTURES = ("diagonal", "full", "scalar")


def structure_matrix(structure, theta: ca.SX, m: int) -> ca.SX:
    """The m x m matrix ``Delta^`` that the parameter vector ``theta`` stands for."""
    if structure == "diagonal":
        return ca.diag(theta)
    if structure == "full":
        return ca.reshape(theta, m, m).T  # row-major: theta = [D11, D12, ..., Dmm]
    if structure == "scalar":
        return theta[0] * ca.SX.eye(m)
    return structure(theta)


def _n_params(structure, m: int, n_params: Optional[int], case: str) -> int:
    if structure == "diagonal":
        return m
    if structure == "full":
        return m * m
    if structure == "scalar":
        return 1
    if callable(structure):
        if not isinstance(n_params, int) or n_params < 1:
            raise DesignError(f"{case}: a custom structure needs n_params, a positive int")
        theta = ca.SX.sym("theta", n_params)
        try:
            D = structure(theta)
        except Exception as exc:  # noqa: BLE001 - user code
            raise DesignError(f"{case}: custom structure raised {type(exc).__name__}: {exc}") from None
        if not isinstance(D, ca.SX) or D.shape != (m, m):
            raise DesignError(f"{case}: custom structure must return an m x m = {m} x {m} SX matrix")
        return n_params
    raise DesignError(f"{case}: structure must be one of {', '.join(_STRUCTURES)} or a callable, got {structure!r}")


def _check_structure(spec) -> None:
    """``structure`` and ``n_params`` of a StateDependent/Case2/Case3 spec (what needs no m)."""
    structure, n_params = spec.structure, spec.n_params
    if isinstance(structure, str):
        if structure not in _STRUCTURES:
            raise DesignError(f"{spec.case}: structure must be one of {', '.join(_STRUCTURES)} or a callable, "
                              f"got {structure!r}")
        if n_params is not None:
            raise DesignError(f"{spec.case}: n_params is for a custom (callable) structure; structure {structure!r} "
                              "fixes the number of parameters itself")
    elif callable(structure):
        if n_params is None:
            raise DesignError(f"{spec.case}: a custom structure needs n_params, a positive int")
        check_count(n_params, f"{spec.case}: n_params", DesignError)
    else:
        raise DesignError(f"{spec.case}: structure must be one of {', '.join(_STRUCTURES)} or a callable, "
                          f"got {structure!r}")


def _spec_expr(value, what: str) -> ca.SX:
    """An expression field of an uncertainty spec (``L``, ``Q``) as SX; its symbols are checked against x later."""
    if value is None:
        raise DesignError(f"{what} is missing: it must be an SX expression of the state x")
    expr = as_sx(value, what, DesignError)
    if expr.numel() == 0:
        raise DesignError(f"{what} is empty")
    return expr


def fro(M: ca.SX) -> ca.SX:
    """Frobenius (Euclidean for vectors) norm."""
    return ca.sqrt(ca.sumsqr(M))


@dataclass(frozen=True)
class StateDependent:
    """Sec. 3: constant ``Delta`` (m x m), ``||Delta b(xi)|| <= ||Delta|| ||L(xi)||`` (eq. ``upb``).

    ``L`` is a known SX expression of the state ``x`` (any shape; its Frobenius
    norm is used). ``structure`` says how ``delta_hat`` fills ``Delta^``:
    ``"diagonal"`` (m parameters), ``"full"`` (m^2, row-major), ``"scalar"``
    (1, ``Delta = d I``) or a callable ``theta -> m x m SX`` with ``n_params``.
    The plant's true ``Delta b`` is ``Delta L`` when ``L`` is m x 1.

    ``law`` is ``"paper"`` (eq. ``case2``) or ``"certainty_equivalence"``
    (not the paper's law, for ``Delta b = Delta L`` with ``L`` m x 1:
    ``u_r = -A^{-1} (D^ L + w ||L||^2)``, no switching term; see the module
    docstring for its ISS bound).

    Parameters
    ----------
    L : casadi.SX
        The known bound ``L(xi)`` of eq. ``upb``, an SX expression of the
        state ``x`` (any shape; m x 1 for ``law="certainty_equivalence"``);
        its symbols are checked against ``x`` when the controller is built.
    structure : {"diagonal", "full", "scalar"} or callable
        How ``delta_hat`` fills ``Delta^``: m parameters on the diagonal
        (default), m^2 row-major, one (``Delta = d I``), or a callable
        ``theta -> m x m SX`` with ``n_params``.
    n_params : int, optional
        Number of parameters of a callable ``structure`` (a positive int);
        only with a callable (the named structures fix it themselves).
    law : {"paper", "certainty_equivalence"}
        The robust law: eq. ``case2`` (default) or certainty equivalence.

    Raises
    ------
    DesignError
        ``L`` missing or empty, an unknown ``structure`` or ``law``, or an
        ``n_params`` missing for a callable structure (or given for a named one).

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> unc = es.StateDependent(L=ca.vertcat(1 + x[0] ** 2), structure="scalar")
    >>> unc.case, unc.equation, unc.law
    ('state_dependent', 'Sec. 3, eq. case2', 'paper')
    """

    L: ca.SX
    structure: Union[str, Callable] = "diagonal"
    n_params: Optional[int] = None
    law: str = "paper"

    case = "state_dependent"
    equation = "Sec. 3, eq. case2"

    def __post_init__(self) -> None:
        object.__setattr__(self, "L", _spec_expr(self.L, f"{self.case} L"))
        _check_structure(self)
        if not isinstance(self.law, str) or self.law not in LAWS:
            raise DesignError(f"{self.case} law must be one of {', '.join(repr(v) for v in LAWS)}, got {self.law!r}")


@dataclass(frozen=True)
class Case1:
    """Sec. 4 Case 1: ``Delta b = Delta(t)``, an m-vector; ``delta_hat`` has m entries (eq. ``case1``).

    The default ``uncertainty`` of :class:`esiac_sym.Design`; it takes no
    parameters, and its robust term has no switching (``u_r = -A^{-1} (w + D^)``).

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.Case1().equation
    'Sec. 4, eq. case1'
    """

    case = "case1"
    equation = "Sec. 4, eq. case1"
    structure = "vector"


@dataclass(frozen=True)
class Case2(StateDependent):
    """Sec. 4 Case 2: as :class:`StateDependent` with a time-varying ``Delta(t)`` (eq. ``case2``).

    Parameters
    ----------
    L : casadi.SX
        The known bound ``L(xi)``, an SX expression of the state ``x``, as for
        :class:`StateDependent`.
    structure : {"diagonal", "full", "scalar"} or callable
        How ``delta_hat`` fills ``Delta^``, as for :class:`StateDependent`.
    n_params : int, optional
        Number of parameters of a callable ``structure``.
    law : {"paper", "certainty_equivalence"}
        Eq. ``case2`` (default) or certainty equivalence (not the paper's law).

    Raises
    ------
    DesignError
        As for :class:`StateDependent`.
    """

    case = "case2"
    equation = "Sec. 4, eq. case2"


@dataclass(frozen=True)
class Case3:
    """Sec. 4 Case 3: ``Delta b = Delta(t) (Q(xi) + eta(t))``, ``||eta|| <= C1`` (eqs. ``affine``, ``case3``).

    ``Q`` is a known m x 1 SX expression of ``x``; ``C1 > 0`` the known bound
    on the unknown ``eta``; ``structure`` as for :class:`StateDependent`.

    Parameters
    ----------
    Q : casadi.SX
        ``Q(xi)``, m x 1, an SX expression of the state ``x`` (its size and
        symbols are checked when the controller is built).
    C1 : float
        The known bound on ``||eta(t)||``, a positive number.
    structure : {"diagonal", "full", "scalar"} or callable
        How ``delta_hat`` fills ``Delta^``, as for :class:`StateDependent`.
    n_params : int, optional
        Number of parameters of a callable ``structure``.

    Raises
    ------
    DesignError
        ``Q`` missing or empty, a ``C1`` that is not a positive number, or a
        bad ``structure``/``n_params``.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> es.Case3(Q=ca.vertcat(ca.cos(x[0])), C1=0.5).C1
    0.5
    """

    Q: ca.SX
    C1: float
    structure: Union[str, Callable] = "diagonal"
    n_params: Optional[int] = None

    case = "case3"
    equation = "Sec. 4, eq. case3"

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _spec_expr(self.Q, "Case 3 Q"))
        object.__setattr__(self, "C1", check_number(self.C1, "Case 3 C1 (bound on |eta|)", DesignError, above=0))
        _check_structure(self)


@dataclass(frozen=True)
class PhysicalParameters:
    """Beyond the paper: the uncertainty is the model's own physical parameters (``System.parameters``).

    For a mechanical System that declares parameters uncertain (a payload's mass from
    :func:`esiac_sym.library.from_urdf` with a :class:`~esiac_sym.library.Payload`, or any
    :class:`~esiac_sym.Parameters` of :meth:`esiac_sym.System.mechanical`), ``delta_hat`` is the
    estimate ``theta^`` of the parameters themselves, in their units (kg, ...), and the controller is
    certainty equivalence in torque form: the design's inverse dynamics at ``theta^``::

        u = ID(q, q', a_s; theta^),   a_s = Abar^-1 (v_s - c)   (y = q: a_s = v_s),

    which at ``theta^ = theta`` cancels the whole difference (inertia, Coriolis and gravity terms),
    not only the slow-motion gravity term. With ``e = theta - theta^`` and the exact regressor
    ``Y = d ID / d theta`` (the dynamics are affine in the parameters), ``y^(r) = v_s - A(x, theta)
    Y(x, a_s) e``, so eq. ``general`` reads::

        dV/dt = -|z|^2 - 2 w' A(x, theta) Y e <= -|z|^2 + 2 |w| ||A(x, theta) Y||_F |e|,

    ISS from ``e`` to ``z`` on the domain (``|w| <= ||Bt' P|| |z|`` and ``2 a b <= a^2 / 2 + 2 b^2``
    give ``dV/dt <= -|z|^2 / 2 + 2 ||Bt' P||^2 l^2 |e|^2``, ``l = max ||A Y||_F`` on the domain and
    the prior). No switching term, no chattering. Needs ``p = m`` and a mechanical form.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.PhysicalParameters().case
    'parameters'
    """

    case = "parameters"
    equation = "certainty equivalence in torque form, u = ID(q, q', a_s; theta^) (not the paper's law)"
    structure = "parameters"


Uncertainty = Union[StateDependent, Case1, Case2, Case3, PhysicalParameters]


@dataclass(frozen=True)
class Controller:
    """The ISS controller as CasADi functions (of ``x``, ``yd`` and, where they use it, ``delta_hat``).

    Made by :func:`build_controller`. ``yd`` is the stacked reference of
    :class:`ReferenceModel` (``layout``).
    Functions: ``controller -> u`` (``u_n + u_r``), ``nominal -> u_n``,
    ``robust -> u_r``, ``error -> z``, ``lyapunov -> V = z' P z``,
    ``vdot(x, yd, delta_hat, delta_b) -> dV/dt`` along eq. ``general`` for a
    given true ``Delta b``, and ``iss_bound(x, yd, delta_hat, delta_true)`` ->
    the bound the proof gives (with the boundary layer's term when used).
    ``law`` is ``"paper"`` or ``"certainty_equivalence"``; ``switches`` says
    whether ``u_r`` contains ``phi(w)`` (``sign`` or its boundary layer):
    false for Case 1, the nominal law and certainty equivalence.

    Parameters
    ----------
    case : str
        ``"nominal"``, ``"case1"``, ``"state_dependent"``, ``"case2"`` or ``"case3"``.
    equation : str
        The paper's equation of the law, e.g. ``"Sec. 4, eq. case1"``.
    n_params : int
        Number of entries of ``delta_hat`` (0 for the nominal law).
    switching : Sign or BoundaryLayer
        The ``phi`` of the switching term (used only when ``switches``).
    controller : casadi.Function
        ``(x, yd, delta_hat) -> u = u_n + u_r`` (eq. ``full``).
    nominal : casadi.Function
        ``(x, yd) -> u_n`` (eq. ``norm``).
    robust : casadi.Function
        ``(x, yd, delta_hat) -> u_r`` (eq. ``case1``, ``case2`` or ``case3``).
    error : casadi.Function
        ``(x, yd) -> z``, the tracking errors and their derivatives.
    lyapunov : casadi.Function
        ``(x, yd) -> V = z' P z``.
    vdot : casadi.Function
        ``(x, yd, delta_hat, delta_b) -> dV/dt`` along eq. ``general``.
    iss_bound : casadi.Function
        ``(x, yd, delta_hat, delta_true) -> `` the bound on ``dV/dt`` the proof gives.
    delta_matrix : casadi.Function
        ``delta_hat -> Delta^``, the matrix (Case 1: the vector) the parameters stand for.
    structure : str
        ``"vector"`` (Case 1), ``"none"`` (nominal), ``"diagonal"``, ``"full"``,
        ``"scalar"`` or ``"custom"``.
    bound_text : str
        The ISS bound as text, e.g. ``"-|z|^2 + |e_Delta|^2 / 2"``.
    extra : tuple of (str, float)
        Further numbers for the design record (Case 3: ``C1``).
    law : {"paper", "certainty_equivalence"}
        The robust law.
    switches : bool
        Whether ``u_r`` contains ``phi(w)``.
    switched : casadi.Function, optional
        ``(x, yd, delta_hat) -> (u_c, U, s)`` with ``u = u_c + U sign(s)``
        exactly, when the law switches with the exact sign; None otherwise.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> ctl = es.design(pendulum, es.Design(gains=es.ExplicitGains([[1, 1]]), mes=None)).controller
    >>> ctl.case, ctl.n_params, ctl.switches
    ('case1', 1, False)
    >>> round(float(ctl.controller([0.1, 0.0], [0.0, 1.0, 0.0], [0.5])), 6)  # x, yd = (yd, yd', yd''), delta_hat
    2.328367
    """

    case: str
    equation: str
    n_params: int
    switching: Switching
    controller: ca.Function = field(repr=False)
    nominal: ca.Function = field(repr=False)
    robust: ca.Function = field(repr=False)
    error: ca.Function = field(repr=False)
    lyapunov: ca.Function = field(repr=False)
    vdot: ca.Function = field(repr=False)
    iss_bound: ca.Function = field(repr=False)
    delta_matrix: ca.Function = field(repr=False)
    structure: str = "vector"
    bound_text: str = ""
    extra: Tuple[Tuple[str, float], ...] = ()
    law: str = "paper"
    switches: bool = True
    #: ``(x, yd, delta_hat) -> (u_c, U, s)`` with ``u = u_c + U sign(s)`` exactly, when the law switches with the
    #: exact sign (``s = w = Bt' P z``); None otherwise. Used by the set-valued integrator of the stiff loop.
    switched: Optional[ca.Function] = field(default=None, repr=False)

    def to_dict(self) -> dict:
        d = {
            "case": self.case,
            "equation": self.equation,
            "n_params": self.n_params,
            "structure": self.structure if isinstance(self.structure, str) else "custom",
            # Case 1 (eq. case1), the nominal law and certainty equivalence have no switching term
            "switching": self.switching.to_dict() if self.switches else None,
            "matrix_norm": "Frobenius (Euclidean for vectors)",
            "iss_bound": self.bound_text,
            **{k: v for k, v in self.extra},
        }
        if self.law != "paper":  # the paper's record stays as it was
            d["law"] = self.law
            d["law_text"] = f"{_CE_LABEL}: u_r = -A^-1 (Delta_hat L + w ||L||^2)"
        return d


def _right_solve(A: ca.SX, v: ca.SX) -> ca.SX:
    """``A^{-1} v`` for square A, ``A' (A A')^{-1} v`` for a wide A, by linear solves."""
    if A.size1() == A.size2():
        return ca.solve(A, v)
    return ca.mtimes(A.T, ca.solve(ca.mtimes(A, A.T), v))


def _check_state_expr(expr, x: ca.SX, what: str) -> ca.SX:
    expr = _spec_expr(expr, what)
    try:
        check_expression(expr, x, what)
    except ModelError as exc:
        raise DesignError(str(exc)) from None
    return expr


def _function(nm, ins, inames, outs, onames) -> ca.Function:
    return ca.Function(nm, ins, outs, inames, onames)


def build_controller(lin: Linearization, gains: Gains, cert: Certificate, ref: ReferenceModel,
                     uncertainty: Optional[Uncertainty], switching: Optional[Switching] = None) -> Controller:
    """Build ``u = u_n + u_r`` for the given uncertainty (or ``u = u_n`` when None).

    Parameters
    ----------
    lin : Linearization
        The input-output linearization (:func:`linearize`).
    gains : Gains
        The gains of eq. ``feedback`` (:func:`design_gains`).
    cert : Certificate
        ``P``, ``Bt`` of eq. ``lyap`` (:func:`lyapunov_certificate`).
    ref : ReferenceModel
        The reference layout (:func:`build_reference`); sets the size of ``yd``.
    uncertainty : StateDependent, Case1, Case2, Case3 or None
        The uncertainty the robust term is for; None: the nominal law ``u = u_n``.
    switching : Sign or BoundaryLayer, optional
        ``phi`` of the switching term; default :class:`Sign`.

    Returns
    -------
    Controller
        The controller and its companions as CasADi functions.

    Raises
    ------
    DesignError
        Malformed ``L``/``Q``/``C1``/structure, an unknown ``uncertainty`` or
        ``switching`` type, or an ``L``/``Q`` of the wrong size.

    Notes
    -----
    With internal dynamics (``sum r_i < n``, only when the linearization
    allowed it) the controller still tracks the outputs, but nothing checks
    that the zero dynamics stay bounded: the paper's results assume ``= n``.
    """
    system = lin.system
    switching = Sign() if switching is None else switching
    if not isinstance(switching, (Sign, BoundaryLayer)):
        raise DesignError(f"switching must be Sign() or BoundaryLayer(eps), got {type(switching).__name__}")
    x, m = system.x, system.m
    rd = lin.relative_degree
    yd = ca.SX.sym("yd", ref.size)
    P = ca.DM(cert.P)
    Bt = ca.DM(cert.Bt)
    # tracking errors z (eq. before tildA) and v_s (eq. feedback)
    z_parts, vs_parts, off = [], [], 0
    for i, r in enumerate(rd):
        zi = [lin.lie[i][k] - yd[off + k] for k in range(r)]
        z_parts.extend(zi)
        vs_parts.append(yd[off + r] - sum(gains.K[i][k] * zi[k] for k in range(r)))
        off += r + 1
    z = ca.vertcat(*z_parts)
    vs = ca.vertcat(*vs_parts)
    w = ca.mtimes(Bt.T, ca.mtimes(P, z))
    A, b = lin.A_expr, lin.b_expr

    extra: Tuple[Tuple[str, float], ...] = ()
    u_direct = None  # the law's u when it is not u_of(rho) (PhysicalParameters)
    law = getattr(uncertainty, "law", "paper")
    switches = uncertainty is not None and not isinstance(uncertainty, (Case1, PhysicalParameters)) and law == "paper"
    if uncertainty is None:
        case, equation, structure, n_params = "nominal", "eq. norm", "none", 0
        theta = ca.SX.sym("delta_hat", 0)
        rho = ca.SX.zeros(m, 1)

        def D_of(th):
            return ca.SX.zeros(m, 1)

        def bound(th, tt):  # Delta b = 0 assumed
            return -ca.sumsqr(z)

        bound_text = "-|z|^2 (nominal: Delta b = 0)"
    elif isinstance(uncertainty, Case1):
        case, equation, structure, n_params = uncertainty.case, uncertainty.equation, "vector", m
        theta = ca.SX.sym("delta_hat", n_params)

        def D_of(th):
            return th

        def bound(th, tt):
            return -ca.sumsqr(z) + 0.5 * ca.sumsqr(tt - th)

        rho = w + theta
        bound_text = "-|z|^2 + |e_Delta|^2 / 2"
    elif isinstance(uncertainty, (StateDependent, Case3)):
        case, equation = uncertainty.case, uncertainty.equation
        structure = uncertainty.structure
        n_params = _n_params(structure, m, uncertainty.n_params, case)
        theta = ca.SX.sym("delta_hat", n_params)

        def D_of(th):
            return structure_matrix(structure, th, m)

        Dh = D_of(theta)
        kap = switching.kappa_eps
        phi = switching.apply(w)
        lam = ca.SX.sym("lambda", m)  # phi(w) as a symbol: u is affine in it (the structure of the stiff loop)
        if isinstance(uncertainty, Case3):
            Q = _check_state_expr(uncertainty.Q, x, "Case 3 Q")
            if Q.shape != (m, 1):
                raise DesignError(f"Case 3 Q must be m x 1 = {m} x 1, got {Q.size1()} x {Q.size2()}")
            C1 = check_number(uncertainty.C1, "Case 3 C1 (bound on |eta|)", DesignError, above=0)
            nQ2 = ca.sumsqr(Q)
            rho = w * nQ2 + ca.mtimes(Dh, Q) + fro(Dh) * C1 * phi + w * C1 ** 2
            rho_lam = w * nQ2 + ca.mtimes(Dh, Q) + fro(Dh) * C1 * lam + w * C1 ** 2
            bound_text = "-|z|^2 + |e_Delta|_F^2" + (" + 2 |D^|_F C1 m kappa eps" if kap else "")

            def bound(th, tt):
                return -ca.sumsqr(z) + ca.sumsqr(D_of(tt) - D_of(th)) + 2 * fro(D_of(th)) * C1 * m * kap

            extra = (("C1", C1),)
        elif law == "certainty_equivalence":
            L = _check_state_expr(uncertainty.L, x, f"{case} L")
            if L.shape != (m, 1):
                raise DesignError(f"{case} L must be m x 1 = {m} x 1 for law='certainty_equivalence' "
                                  f"(Delta b = Delta L), got {L.size1()} x {L.size2()}")
            setting = "Sec. 3" if case == "state_dependent" else "Sec. 4 Case 2, Delta(t)"
            equation = f"{_CE_LABEL} for Delta b = Delta L ({setting})"
            rho = ca.mtimes(Dh, L) + w * ca.sumsqr(L)
            bound_text = f"-|z|^2 + |e_Delta|_F^2 / 2 ({_CE_LABEL}; no switching term)"

            def bound(th, tt):
                return -ca.sumsqr(z) + 0.5 * ca.sumsqr(D_of(tt) - D_of(th))
        else:
            L = _check_state_expr(uncertainty.L, x, f"{case} L")
            nL = fro(L)
            rho = w * ca.sumsqr(L) + fro(Dh) * nL * phi
            rho_lam = w * ca.sumsqr(L) + fro(Dh) * nL * lam
            bound_text = "-|z|^2 + |e_Delta|_F^2 / 2" + (" + 2 |D^|_F |L| m kappa eps" if kap else "")

            def bound(th, tt):
                return -ca.sumsqr(z) + 0.5 * ca.sumsqr(D_of(tt) - D_of(th)) + 2 * fro(D_of(th)) * nL * m * kap
    elif isinstance(uncertainty, PhysicalParameters):
        par, mech = system.parameters, lin.mechanical
        if par is None:
            raise DesignError("PhysicalParameters: the model declares no uncertain parameters (System.mechanical("
                              "..., parameters=es.Parameters(...)), or from_urdf(..., "
                              "payload=es.library.Payload(...)))")
        if mech is None or system.p != m:
            raise DesignError("PhysicalParameters: certainty equivalence in torque form needs a mechanical form with "
                              f"as many inputs as outputs (p = {system.p}, m = {m})")
        case, equation, structure, n_params = uncertainty.case, uncertainty.equation, "parameters", par.k
        theta = ca.SX.sym("delta_hat", n_params)

        def D_of(th):
            return th

        a_s = ca.solve(mech.Abar, vs - mech.c)
        u_direct = par.apply(a_s, theta)
        rho = vs - b - ca.mtimes(A, u_direct)  # A u = v_s - b - rho, as every law (eq. delta: delta = Delta b - rho)
        Y = par.regressor(a_s)
        nw = fro(w)

        def bound(th, tt):
            A_t = ca.mtimes(mech.Abar, ca.solve(par.at(par.M, tt), ca.SX.eye(system.p)))
            return -ca.sumsqr(z) + 2 * nw * fro(ca.mtimes(A_t, Y)) * fro(tt - th)

        bound_text = ("-|z|^2 + 2 |w| ||A(x, theta) Y||_F |e_theta| (certainty equivalence in torque form, not the "
                      "paper's law; Y = d ID / d theta, exact)")
    else:
        raise DesignError(
            f"uncertainty must be StateDependent, Case1, Case2, Case3 or PhysicalParameters, "
            f"got {type(uncertainty).__name__}"
        )

    mech = lin.mechanical

    def u_of(rh):
        if mech is not None and system.p == m:
            # A^{-1} v = M Abar^{-1} v and b = c + A fM: u = M Abar^{-1} (v_s - c - rho) - fM, no M^{-1}
            return mech.apply(ca.solve(mech.Abar, vs - mech.c - rh))
        return _right_solve(A, vs - b - rh)

    if mech is not None and system.p == m:
        u_n = mech.apply(ca.solve(mech.Abar, vs - mech.c))
        u_r = -ca.mtimes(mech.M, ca.solve(mech.Abar, rho))
    else:
        u_n = _right_solve(A, vs - b)
        u_r = -_right_solve(A, rho)
    u = u_of(rho)
    if u_direct is not None:
        u, u_r = u_direct, u_direct - u_n
    switched = None
    if switches and isinstance(switching, Sign):
        # u = u_c + U sign(w) exactly (u is affine in sign(w)): what a set-valued (implicit) step needs
        u_lam = u_of(rho_lam)
        zero = ca.DM.zeros(m, 1)
        switched = _function("switched", [x, yd, theta], ["x", "yd", "delta_hat"],
                         [ca.substitute(u_lam, lam, zero), ca.jacobian(u_lam, lam), w], ["u_c", "U", "s"])
    delta_b = ca.SX.sym("delta_b", m)
    delta_true = ca.SX.sym("delta_true", n_params)
    delta = delta_b - rho  # eq. delta, with A u_r = -A A^{-1} rho = -rho (A A^+ = I when p > m)
    vdot = -ca.sumsqr(z) + 2 * ca.dot(w, delta)  # eq. general
    args, names = [x, yd, theta], ["x", "yd", "delta_hat"]

    def mk(nm, ins, inames, out, oname):
        return ca.Function(nm, ins, [out], inames, [oname])

    return Controller(
        case=case,
        equation=equation,
        n_params=n_params,
        switching=switching,
        controller=mk("controller", args, names, u, "u"),
        nominal=mk("nominal", [x, yd], ["x", "yd"], u_n, "u_n"),
        robust=mk("robust", args, names, u_r, "u_r"),
        error=mk("error", [x, yd], ["x", "yd"], z, "z"),
        lyapunov=mk("lyapunov", [x, yd], ["x", "yd"], ca.mtimes(z.T, ca.mtimes(P, z)), "V"),
        vdot=mk("vdot", args + [delta_b], names + ["delta_b"], vdot, "Vdot"),
        iss_bound=mk("iss_bound", args + [delta_true], names + ["delta_true"], bound(theta, delta_true), "bound"),
        delta_matrix=mk("delta_matrix", [theta], ["delta_hat"], D_of(theta), "Delta"),
        structure=structure if isinstance(structure, str) else "custom",
        bound_text=bound_text,
        extra=extra,
        law=law,
        switches=switches,
        switched=switched,
    )
