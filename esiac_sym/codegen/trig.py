"""Trigonometric simplification of SX functions before code generation (helper of :mod:`esiac_sym.codegen.generate`).

A manipulator's dynamics hold ``sin`` and ``cos`` of sums of joint angles
(``cos(q1 + q2)``, ``sin(q1 + q2 + q3)``, ...): the absolute angle of link k is
``q1 + ... + qk``. CasADi's SX graph keeps each such call, often several copies
of it (SX does not merge equal subexpressions), so the generated C pays for
one libm call per copy. A hand-written controller calls ``sincos`` once per
joint and forms the sums by the angle-sum formulas

    sin(a + b) = sin a cos b + cos a sin b,    cos(a + b) = cos a cos b - sin a sin b.

:func:`simplify_trig` does that rewrite on the expression graph, then merges
common subexpressions of all outputs together (:func:`casadi.cse`):

* every ``sin``/``cos`` whose argument is ``+-x_i +- x_j +- ...`` (two or more
  distinct input entries, coefficients exactly +-1, no constant) is rebuilt
  from ``sin x_i``, ``cos x_i`` of the individual entries, summed in input
  order so that prefix sums (``q1 + q2`` inside ``q1 + q2 + q3``) share their
  partial products;
* any other operation is rebuilt as it was, so results elsewhere are bit for
  bit those of the original graph; only the rewritten terms differ, by
  rounding (a few ulp of ``max(|sin|, |cos|)`` per angle of the sum: about
  1e-16 absolute, well inside the generated code's 1e-12 contract).

The rewrite only reads the graph's instructions (``Function.instruction_*``);
a graph with an instruction it does not know (a call node, ...) is returned
unchanged apart from :func:`casadi.cse`.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import casadi as ca

__all__ = ["simplify_trig", "trig_calls", "trig_angles"]

_Lin = Optional[Tuple[Dict[Tuple[int, int], float], float]]  # {(input, nz): coefficient}, constant

_TRIG = (ca.OP_SIN, ca.OP_COS)
_NO_VALUE = (ca.OP_OUTPUT,)


def _linear(op: int, args: List[_Lin]) -> _Lin:
    """Linear form of ``op(args)`` in the inputs, or None if it is not linear."""
    if any(a is None for a in args):
        return None
    if op == ca.OP_ASSIGN:
        return args[0]
    if op == ca.OP_NEG:
        d, c = args[0]
        return {k: -v for k, v in d.items()}, -c
    if op == ca.OP_TWICE:
        d, c = args[0]
        return {k: 2 * v for k, v in d.items()}, 2 * c
    if op in (ca.OP_ADD, ca.OP_SUB):
        (d1, c1), (d2, c2) = args
        sgn = 1.0 if op == ca.OP_ADD else -1.0
        d = dict(d1)
        for k, v in d2.items():
            d[k] = d.get(k, 0.0) + sgn * v
        return {k: v for k, v in d.items() if v != 0.0}, c1 + sgn * c2
    if op == ca.OP_MUL:
        (d1, c1), (d2, c2) = args
        if not d1:
            d1, c1, d2, c2 = d2, c2, d1, c1
        if d2:
            return None  # product of two non-constants
        return {k: v * c2 for k, v in d1.items() if v * c2 != 0.0}, c1 * c2
    return None


class _SinCos:
    """``sin`` and ``cos`` of signed sums of input entries, built once and shared."""

    def __init__(self, inputs: List[ca.SX]):
        self._inputs = inputs
        self._memo: Dict[Tuple[Tuple[Tuple[int, int], int], ...], Tuple[ca.SX, ca.SX]] = {}

    def __call__(self, terms: Tuple[Tuple[Tuple[int, int], int], ...]) -> Tuple[ca.SX, ca.SX]:
        if terms in self._memo:
            return self._memo[terms]
        if len(terms) == 1:
            (i, nz), sign = terms[0]
            x = self._inputs[i].nz[nz]
            s, c = ca.sin(x), ca.cos(x)
            out = (s if sign > 0 else -s, c)
        else:
            s1, c1 = self(terms[:-1])
            s2, c2 = self(terms[-1:])
            out = (s1 * c2 + c1 * s2, c1 * c2 - s1 * s2)
        self._memo[terms] = out
        return out


def _angle_sum(lin: _Lin) -> Optional[Tuple[Tuple[Tuple[int, int], int], ...]]:
    """The signed terms of ``lin`` if it is a sum of >= 2 distinct entries with coefficients +-1, else None."""
    if lin is None:
        return None
    d, c = lin
    if c != 0.0 or len(d) < 2 or any(abs(v) != 1.0 for v in d.values()):
        return None
    return tuple((k, 1 if d[k] > 0 else -1) for k in sorted(d))


def trig_calls(f: ca.Function) -> int:
    """Number of ``sin``/``cos`` operations in the SX function ``f``."""
    return sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) in _TRIG)


def trig_angles(f: ca.Function) -> int:
    """Number of distinct arguments of ``sin``/``cos`` in ``f`` after CSE: the libm calls of the C.

    gcc merges ``sin(a)`` and ``cos(a)`` of one argument into one ``sincos``
    call at ``-O2``, so this counts what the generated code pays for.
    """
    g = ca.Function("g", f.sx_in(), list(ca.cse(list(f.call(f.sx_in())))))
    _, n_orig, _ = _walk(g, g.sx_in(), rewrite=False)
    return n_orig


def simplify_trig(f: ca.Function) -> ca.Function:
    """``f`` with sines and cosines of angle sums rewritten by the angle-sum formulas, then CSE'd.

    Parameters
    ----------
    f : casadi.Function
        An SX function with dense column-vector inputs and outputs.

    Returns
    -------
    casadi.Function
        Same name, inputs and outputs; its expressions rewritten (see the
        module docstring). Equal to ``f`` to rounding: bit for bit except where
        a ``sin``/``cos`` of a sum was rewritten.

    Examples
    --------
    >>> q = ca.SX.sym("q", 2)
    >>> f = ca.Function("f", [q], [ca.cos(q[0]) * ca.sin(q[1]) + ca.cos(q[0] + q[1]) + ca.cos(q[0] + q[1])])
    >>> trig_angles(f), trig_angles(simplify_trig(f))
    (3, 2)
    """
    ins = f.sx_in()
    rebuilt = _rebuild(f, ins)
    outs = f.call(ins) if rebuilt is None else rebuilt
    outs = list(ca.cse(list(outs)))  # jointly: outputs share subexpressions too
    return ca.Function(f.name(), ins, outs, list(f.name_in()), list(f.name_out()))


def _rebuild(f: ca.Function, ins: List[ca.SX]) -> Optional[List[ca.SX]]:
    """The outputs of ``f`` rebuilt with the rewrite, or None if not possible or not fewer angles."""
    if not f.is_a("SXFunction") or f.has_free():
        return None
    outs, n_orig, n_new = _walk(f, ins, rewrite=True)
    if outs is None or n_new >= n_orig:
        return None
    return outs


def _key(lin: _Lin):
    d, c = lin
    return tuple(sorted(d.items())), c


def _walk(f: ca.Function, ins: List[ca.SX], rewrite: bool):
    """Rebuild ``f`` instruction by instruction; also count the distinct linear trig arguments.

    Returns ``(outputs or None, angles before, angles after the rewrite)``;
    angles are counted only where the argument is linear in the inputs (the
    others are the same in both graphs).
    """
    work: Dict[int, ca.SX] = {}
    lin: Dict[int, _Lin] = {}
    outs = [ca.SX.zeros(f.sparsity_out(i)) for i in range(f.n_out())]
    sincos = _SinCos(ins)
    before, after = set(), set()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i_in, i_out = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            work[i_out[0]] = ins[i_in[0]].nz[i_in[1]]
            lin[i_out[0]] = ({(i_in[0], i_in[1]): 1.0}, 0.0)
        elif op == ca.OP_OUTPUT:
            outs[i_out[0]].nz[i_out[1]] = work[i_in[0]]
        elif op == ca.OP_CONST:
            value = f.instruction_constant(k)
            work[i_out[0]] = ca.SX(value)
            lin[i_out[0]] = ({}, value)
        elif op in _TRIG and lin[i_in[0]] is not None and (not rewrite or _angle_sum(lin[i_in[0]]) is None):
            before.add(_key(lin[i_in[0]]))
            after.add(_key(lin[i_in[0]]))
            work[i_out[0]] = ca.SX.unary(op, work[i_in[0]])
            lin[i_out[0]] = None
        elif op in _TRIG and lin[i_in[0]] is not None:
            terms = _angle_sum(lin[i_in[0]])
            before.add(_key(lin[i_in[0]]))
            after.update(_key(({t: 1.0}, 0.0)) for t, _ in terms)
            s, c = sincos(terms)
            work[i_out[0]] = s if op == ca.OP_SIN else c
            lin[i_out[0]] = None
        elif len(i_in) in (1, 2) and len(i_out) == 1:
            args = [work[i] for i in i_in]
            try:
                value = ca.SX.unary(op, args[0]) if len(args) == 1 else ca.SX.binary(op, args[0], args[1])
            except (RuntimeError, NotImplementedError, TypeError):
                return None, len(before), len(after)
            lin_args = [lin[i] for i in i_in]
            work[i_out[0]] = value
            lin[i_out[0]] = _linear(op, lin_args)
        else:
            return None, len(before), len(after)
    return outs, len(before), len(after)
