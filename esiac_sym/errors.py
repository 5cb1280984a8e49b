"""One exception hierarchy for the whole pipeline.

Every error the library raises on purpose is an :class:`EsiacError`; each
subclass also subclasses the builtin it is closest to, so callers that only
know Python's builtins still catch it sensibly (python-control does the same
with ``ControlDimension(ValueError)``).

The command line maps ``EsiacError`` to exit code 1 and usage errors to 2.
"""

__all__ = [
    "EsiacError",
    "ModelError",
    "LinearizationError",
    "DesignError",
    "CodegenError",
    "SimulationError",
]


class EsiacError(Exception):
    """Base class of every error raised by esiac_sym on purpose.

    Never raised directly: every error esiac_sym raises on purpose is one of
    its subclasses below.
    Catch it to catch them all (the command line maps it to exit code 1).
    """


class ModelError(EsiacError, ValueError):
    """The model file or the :class:`~esiac_sym.System` it defines is malformed.

    Raised by :func:`esiac_sym.load_model_file` when a model file is missing,
    not Python, fails while running or defines no valid ``system``, by
    :class:`esiac_sym.System` on a malformed field (the message names it), and
    by the ready-made models of :mod:`esiac_sym.library` on bad parameters,
    and by :func:`esiac_sym.to_control` for names python-control cannot use.
    Also a :class:`ValueError`.
    """


class LinearizationError(EsiacError, ValueError):
    """An assumption of input-output linearization fails on the domain.

    Raised by :func:`esiac_sym.linearize` (and so by :func:`esiac_sym.design`)
    when Assumption 1 or 2 or the nonsingularity of the decoupling matrix fails
    somewhere on the domain; the message names the quantity and a point where
    it fails. Also a :class:`ValueError`.
    """


class DesignError(EsiacError, ValueError):
    """A design choice (gains, uncertainty, MES, cost, reference) is invalid.

    Raised when a specification is built or used (:class:`esiac_sym.Design`,
    the gains, uncertainty, MES and cost classes, :func:`esiac_sym.design`), and
    on invalid scenarios, campaigns or verification arguments. Also a
    :class:`ValueError`.
    """


class CodegenError(EsiacError, RuntimeError):
    """C code generation, building or writing of the output failed.

    Raised when the generated C cannot be written, compiled or run in the loop
    (for instance no C compiler for a software-in-the-loop run) or an output
    folder cannot be written. Also a :class:`RuntimeError`.
    """


class SimulationError(EsiacError, RuntimeError):
    """A closed-loop simulation failed (integrator failure, divergence, ...).

    Raised by :func:`esiac_sym.simulate` (and the verification and tuning that
    run it) when the integrator fails or the loop diverges. Also a
    :class:`RuntimeError`.
    """
