"""Post-processing of CasADi's C output (helpers of :mod:`esiac_sym.codegen.generate`).

CasADi 3.8's code generator leaves three things that a strict embedded build
rejects; each is fixed here by a small, checked text transformation:

* ``casadi_real=float`` still prints double literals (``2.5000000000000000e+00``)
  and calls double math functions (``sin``, ``sqrt``, ``fmax``): with
  :func:`to_single` every floating literal outside comments and strings gets the
  shortest decimal that rounds to the same ``float`` plus an ``f`` suffix, and
  every C99 math call its ``float`` variant (``sinf``, ``sqrtf``, ``fmaxf``), so
  ``-Wdouble-promotion -Werror`` builds clean;
* unused parameters (``iw``, ``w``, ``mem``) warn under ``-Wextra``:
  :func:`silence_unused_parameters` adds ``(void)name;`` before the last
  ``return`` of the function (after all declarations, valid C89 and C99);
* a call to a function that C99 lacks (CasADi prints ``erfinv(x)`` verbatim)
  would only fail at the user's compiler: :func:`check_calls` raises first;
* ``sin(a)`` and ``cos(a)`` of one angle end up far apart (CasADi orders the
  code depth first from the outputs), often across the branches of its
  ``arg[i] ? arg[i][j] : 0`` reads, and gcc merges the pair into one ``sincos``
  call only within a basic block: :func:`pair_sincos` moves the second of each
  pair next to the first (code generated without register reuse, so the move
  is a plain reordering of single assignments).

Every transformation works on code only: comments and string literals pass
through untouched.
"""

from __future__ import annotations

import re
from typing import Iterable, List, Tuple

import numpy as np

from ..errors import CodegenError
from .render import render

__all__ = ["C99_MATH", "split_code", "to_single", "silence_unused_parameters", "check_calls", "make_static",
           "pair_sincos", "fuse_sincosf", "SINCOSF_LIMIT"]

#: C99 <math.h> functions on double; each has a float variant with suffix ``f``.
C99_MATH = frozenset(
    """acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1 frexp ilogb
    ldexp log log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc lgamma tgamma
    ceil floor nearbyint rint lrint llrint round lround llround trunc fmod remainder remquo copysign nan
    nextafter fdim fmax fmin fma""".split()
)
_C_CALL_KEYWORDS = frozenset("if while for switch return sizeof defined".split())

_SEGMENTS = re.compile(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.S)
_FLOAT_LITERAL = re.compile(
    r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])"
)
_MATH_CALL = re.compile(r"(?<![\w.>])(" + "|".join(sorted(C99_MATH, key=len, reverse=True)) + r")(?=\s*\()")
_CALL = re.compile(r"(?<![\w.>])([A-Za-z_]\w*)\s*\(")
_FLT_MAX = float(np.finfo(np.float32).max)
_FLT_TRUE_MIN = float(np.finfo(np.float32).smallest_subnormal)


def split_code(src: str) -> List[Tuple[bool, str]]:
    """Split C source into ``(is_code, text)`` pieces; comments and literals are not code."""
    out, pos = [], 0
    for m in _SEGMENTS.finditer(src):
        if m.start() > pos:
            out.append((True, src[pos:m.start()]))
        out.append((False, m.group(0)))
        pos = m.end()
    if pos < len(src):
        out.append((True, src[pos:]))
    return out


def _map_code(src: str, fn) -> str:
    return "".join(fn(text) if is_code else text for is_code, text in split_code(src))


def _float_literal(match: re.Match) -> str:
    text = match.group(1)
    value = float(text)
    if value != 0.0 and not (_FLT_TRUE_MIN / 2 <= abs(value) <= _FLT_MAX):
        raise CodegenError(
            f"constant {text} in the generated code does not fit in single precision "
            f"(float holds magnitudes {_FLT_TRUE_MIN:.3g} to {_FLT_MAX:.3g}); use real='double'"
        )
    return np.format_float_scientific(np.float32(value), unique=True, exp_digits=2) + "f"


def to_single(src: str) -> str:
    """Rewrite double literals and double math calls of ``src`` into their float forms.

    Raises
    ------
    CodegenError
        If a constant overflows or underflows single precision.
    """

    def code(text: str) -> str:
        text = _FLOAT_LITERAL.sub(_float_literal, text)
        return _MATH_CALL.sub(lambda m: m.group(1) + "f", text)

    out = _map_code(src, code)
    for is_code, text in split_code(out):
        if is_code and (_FLOAT_LITERAL.search(text) or _MATH_CALL.search(text)):
            raise CodegenError("internal: a double literal or math call survived the single-precision rewrite")
    return out


def check_calls(src: str, allowed_prefixes: Iterable[str]) -> None:
    """Raise CodegenError if ``src`` calls a function that is neither C99 math nor its own.

    Preprocessor lines are skipped (their ``NAME(`` are macros).
    """
    prefixes = tuple(allowed_prefixes)
    floats = {name + "f" for name in C99_MATH}
    for is_code, text in split_code(src):
        if not is_code:
            continue
        for line in text.splitlines():
            if line.lstrip().startswith("#"):
                continue
            for m in _CALL.finditer(line):
                name = m.group(1)
                if name in _C_CALL_KEYWORDS or name in C99_MATH or name in floats or name.startswith(prefixes):
                    continue
                if name in ("CASADI_PREFIX", "CASADI_CAST"):
                    continue
                raise CodegenError(
                    f"the generated C calls {name}(), which is neither a C99 math function nor defined "
                    "in the generated file; the model uses an operation CasADi cannot emit as portable C"
                )


_DEFINITION = re.compile(r"^(?!#)[A-Za-z_][\w \t\*]*?\b([A-Za-z_]\w*)\(([^()]*)\)\s*\{\s*$")


def _param_names(params: str) -> List[str]:
    names = []
    for p in params.split(","):
        p = p.strip()
        if not p or p == "void":
            continue
        idents = re.findall(r"[A-Za-z_]\w*", p)
        if idents:
            names.append(idents[-1])
    return names


def silence_unused_parameters(src: str) -> str:
    """Add ``(void)p;`` for every parameter ``p`` that a multi-line function definition never uses."""
    lines = src.split("\n")
    out: List[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        m = _DEFINITION.match(line)
        if not m:
            out.append(line)
            i += 1
            continue
        end = i + 1
        while end < len(lines) and lines[end] != "}":
            end += 1
        if end == len(lines):
            raise CodegenError(f"internal: no end of the function {m.group(1)} in the generated code")
        body = lines[i + 1:end]
        body_code = _map_code("\n".join(body), lambda t: t)
        unused = [p for p in _param_names(m.group(2)) if not re.search(rf"\b{re.escape(p)}\b", body_code)]
        if unused:
            casts = "  " + " ".join(f"(void){p};" for p in unused)
            if body and re.match(r"^\s*return\b", body[-1]):
                body = body[:-1] + [casts, body[-1]]
            else:
                body = body + [casts]
        out.append(line)
        out.extend(body)
        out.append("}")
        i = end + 1
    return "\n".join(out)


def make_static(src: str, names: Iterable[str]) -> str:
    """Give internal linkage to the definitions of ``names`` that lack ``static`` (defensive).

    CasADi's ``static_aux`` option already makes its helpers static; this
    covers versions or helpers it misses.
    """
    for name in names:
        src = re.sub(rf"^(?!static )((?:const )?(?:casadi_real|casadi_int|int|void)\*? ?\*?\s*{re.escape(name)}\()",
                     r"static \1", src, flags=re.M)
    return src


_TRIG_LINE = re.compile(r"^  (a\d+)=(sin|cos)\((a\d+)\);$")
_BODY = re.compile(r"^static int casadi_f\d+\([^)]*\) \{\n(.*?)^\}\n", re.M | re.S)


def _pair_body(body: str) -> str:
    lines = body.split("\n")
    assigned: dict = {}
    for line in lines:
        m = re.match(r"^  (a\d+)=", line)
        if m:
            assigned[m.group(1)] = assigned.get(m.group(1), 0) + 1
    first: dict = {}  # operand -> (index of its first sin/cos line, function)
    moves = []
    for i, line in enumerate(lines):
        m = _TRIG_LINE.match(line)
        if not m:
            continue
        target, fn, operand = m.groups()
        if assigned.get(target) != 1 or assigned.get(operand) != 1:
            continue  # not single assignment: leave the order alone
        if operand not in first:
            first[operand] = (i, fn)
        elif first[operand][1] != fn and first[operand][0] is not None:
            moves.append((first[operand][0], i))
            first[operand] = (None, fn)
    if not moves:
        return body
    targets = {j: i for i, j in moves}
    after: dict = {}
    for i, j in moves:
        after.setdefault(i, []).append(lines[j])
    out = []
    for k, line in enumerate(lines):
        if k in targets:
            continue
        out.append(line)
        out.extend(after.get(k, ()))
    return "\n".join(out)


def pair_sincos(src: str) -> str:
    """Move each ``aJ=cos(aI);`` next to the ``aK=sin(aI);`` of the same angle (or the reverse).

    Only in function bodies where the registers involved are assigned once (the
    code of a function generated with ``live_variables=False``); the move is
    then a reordering of independent single assignments, so values are
    unchanged. Returns ``src`` with the pairs adjacent.
    """
    return _BODY.sub(lambda m: m.group(0).replace(m.group(1), _pair_body(m.group(1)), 1), src)


#: Below this |x| the fused float sine and cosine reduce the argument themselves; above it (and for NaN, Inf)
#: they call ``sinf`` and ``cosf``.
SINCOSF_LIMIT = 8192.0
_PAIR_CS = re.compile(r"^  (a\d+)=cosf\((a\d+)\);\n  (a\d+)=sinf\(\2\);$", re.M)
_PAIR_SC = re.compile(r"^  (a\d+)=sinf\((a\d+)\);\n  (a\d+)=cosf\(\2\);$", re.M)


def fuse_sincosf(src: str, fn: str, anchor: str) -> str:
    """Adjacent ``cosf``/``sinf`` of one angle (after :func:`pair_sincos` and :func:`to_single`) as one call.

    ``fn`` is the helper's name (static, defined after the line ``anchor``); a pair whose first output is its
    own angle is left alone. Returns ``src`` unchanged when there is no pair.
    """
    def cs(m):
        out_c, ang, out_s = m.groups()
        return m.group(0) if out_c == ang else f"  {fn}({ang}, &{out_s}, &{out_c});"

    def sc(m):
        out_s, ang, out_c = m.groups()
        return m.group(0) if out_s == ang else f"  {fn}({ang}, &{out_s}, &{out_c});"

    new = _PAIR_SC.sub(sc, _PAIR_CS.sub(cs, src))
    if new == src:
        return src
    if new.count(anchor) != 1:
        raise CodegenError("internal: no unique place for the fused sincosf helper")
    return new.replace(anchor, anchor + render("sincosf.c", fn=fn), 1)


_READ = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_DECL = re.compile(r"^  casadi_real a\d+[^;]*;$")
def hoist_argument_checks(src: str, zeros: str = "casadi_zeros") -> str:
    """One NULL check per input argument instead of one per element read.

    CasADi reads every input element as ``arg[i]? arg[i][j] : 0`` (a NULL
    argument reads as zeros). Each function body gets ``const casadi_real*
    const argi = arg[i] ? arg[i] : zeros;`` after its declarations and reads
    ``argi[j]``: the same values (``zeros`` names a static array of zeros as
    long as the longest read), with the test made once.
    """
    longest = [0]

    def body(match: re.Match) -> str:
        text = match.group(1)
        used = {}
        for i, j in _READ.findall(text):
            used[int(i)] = max(used.get(int(i), 0), int(j) + 1)
        if not used:
            return match.group(0)
        longest[0] = max(longest[0], max(used.values()))
        lines = _READ.sub(lambda m: f"arg{m.group(1)}[{m.group(2)}]", text).split("\n")
        k = 0
        while k < len(lines) and _DECL.match(lines[k]):
            k += 1
        heads = [f"  const casadi_real* const arg{i} = arg[{i}] ? arg[{i}] : {zeros};" for i in sorted(used)]
        new = "\n".join(lines[:k] + heads + lines[k:])
        return match.group(0).replace(text, new, 1)

    out = _BODY.sub(body, src)
    if not longest[0]:
        return src
    first = re.search(r"^static int casadi_f\d+\(", out, re.M)
    zeros = f"static const casadi_real {zeros}[{longest[0]}] = {{0}};\n\n"
    return out[:first.start()] + zeros + out[first.start():]
