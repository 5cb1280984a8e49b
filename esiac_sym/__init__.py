"""esiac_sym: symbolic design and C code generation for extremum-seeking-based
indirect adaptive control (Benosman and Xia).

The pipeline, one module per step: :mod:`~esiac_sym.model` ->
:mod:`~esiac_sym.lie` -> :mod:`~esiac_sym.gains` / :mod:`~esiac_sym.lyapunov`
-> :mod:`~esiac_sym.robust`, :mod:`~esiac_sym.mes`, :mod:`~esiac_sym.cost`;
:func:`design` runs them all.
"""

__version__ = "0.1.0"

from .errors import CodegenError, DesignError, EsiacError, LinearizationError, ModelError, SimulationError
from .model import MechanicalForm, ModelFile, System, load_model, load_model_file
from .lie import AssumptionChecks, Linearization, LinearizationOptions, linearize, sample_domain
from .gains import ExplicitGains, Gains, LQRGains, PoleGains, design_gains
from .lyapunov import Certificate, error_matrices, lyapunov_certificate
from .reference import Reference, ReferenceModel, build_reference
from .robust import BoundaryLayer, Case1, Case2, Case3, Controller, Sign, StateDependent, build_controller
from .mes import ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, MESModel, build_mes
from .cost import CostModel, CustomCost, QuadraticCost, build_cost
from .design import Design, DesignResult, design
from .scenario import (Claim, CostBelow, CostBounded, CostDecrease, EstimateError, InitialCost, IntegratorSpec,
                       ISSMargin, Scenario, TrackingErrorBelow)
from .simulate import SimulationResult, simulate
from .verify import VerificationResult, verify_design
from . import library

__all__ = [
    "__version__",
    "EsiacError", "ModelError", "LinearizationError", "DesignError", "CodegenError", "SimulationError",
    "System", "MechanicalForm", "ModelFile", "load_model", "load_model_file",
    "Linearization", "LinearizationOptions", "AssumptionChecks", "linearize", "sample_domain",
    "ExplicitGains", "PoleGains", "LQRGains", "Gains", "design_gains",
    "Certificate", "error_matrices", "lyapunov_certificate",
    "Reference", "ReferenceModel", "build_reference",
    "Sign", "BoundaryLayer", "StateDependent", "Case1", "Case2", "Case3", "Controller", "build_controller",
    "ContinuousMES", "ContinuousMESGen", "DiscreteMES", "DiscreteMESGen", "MESModel", "build_mes",
    "QuadraticCost", "CustomCost", "CostModel", "build_cost",
    "Design", "DesignResult", "design",
    "Scenario", "IntegratorSpec", "Claim", "ISSMargin", "InitialCost", "CostBelow", "CostDecrease", "CostBounded",
    "EstimateError", "TrackingErrorBelow", "simulate", "SimulationResult", "verify_design", "VerificationResult",
    "library",
]
