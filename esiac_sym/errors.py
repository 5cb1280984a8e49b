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
    """Base class of every error raised by esiac_sym on purpose."""


class ModelError(EsiacError, ValueError):
    """The model file or the :class:`~esiac_sym.System` it defines is malformed."""


class LinearizationError(EsiacError, ValueError):
    """An assumption of input-output linearization fails on the domain."""


class DesignError(EsiacError, ValueError):
    """A design choice (gains, uncertainty, MES, cost, reference) is invalid."""


class CodegenError(EsiacError, RuntimeError):
    """C code generation, building or writing of the output failed."""


class SimulationError(EsiacError, RuntimeError):
    """A closed-loop simulation failed (integrator failure, divergence, ...)."""
