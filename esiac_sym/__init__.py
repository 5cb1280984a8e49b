"""esiac_sym: symbolic design and C code generation for extremum-seeking-based
indirect adaptive control (Benosman and Xia).

The package's folders are the pipeline's stages, in the direction the data flows:

* :mod:`esiac_sym.model` -- the user's control-affine system (``System``);
* :mod:`esiac_sym.synthesis` -- the design: linearization, gains and Lyapunov certificate,
  reference, robust ISS controller, MES estimator, cost (:func:`design`);
* :mod:`esiac_sym.codegen` -- embeddable C and its build;
* :mod:`esiac_sym.verify` -- closed-loop simulation on scenarios (data only);
* :mod:`esiac_sym.report` -- tables, figures and ``reports/<name>/``;
* :mod:`esiac_sym.library` -- ready-made models.

Above them: :mod:`esiac_sym.modelfile` loads a model file,
:mod:`esiac_sym.workflow.stages` runs the stages in order (the command line's one call),
:mod:`esiac_sym.workflow.campaigns` runs and reports a model file's robustness campaigns (``--campaign``),
:mod:`esiac_sym.errors` and :mod:`esiac_sym.artifacts` serve every stage.
Each stage's ``__init__`` docstring says what it takes, returns and may import.
"""

from .version import __version__
from .errors import CodegenError, DesignError, EsiacError, LinearizationError, ModelError, SimulationError
from .model.system import MechanicalForm, System
from .model.parameters import Parameters
from .modelfile import ModelFile, load_model, load_model_file
from .synthesis.lie import AssumptionChecks, Linearization, LinearizationOptions, linearize, sample_domain
from .synthesis.gains import ExplicitGains, Gains, LQRGains, PoleGains, design_gains
from .synthesis.lyapunov import Certificate, error_matrices, lyapunov_certificate
from .synthesis.reference import Reference, ReferenceModel, build_reference
from .synthesis.robust import (BoundaryLayer, Case1, Case2, Case3, Controller, PhysicalParameters, Sign, StateDependent,
    build_controller)
from .synthesis.estimator.mes import (ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, FilteredMES,
    MESModel, NewtonMES, build_mes)
from .synthesis.cost import CostModel, CustomCost, QuadraticCost, build_cost
from .synthesis.pipeline import Design, DesignResult, design
from .verify.scenario import (Claim, CostBelow, CostBounded, CostDecrease, EstimateError, InitialCost, IntegratorSpec,
    ISSMargin, Scenario, TrackingErrorBelow)
from .verify.simulate import SimulationResult, simulate
from .verify.campaigns.spec import Campaign
from .verify.plants.mujoco import MuJoCoPlant
from .verify.campaigns.distributions import Choice, Grid, Normal, TruncatedNormal, Uniform
from .verify.verification import VerificationResult
from .workflow.stages import verify_design
from .tuning.identifiability import analyse_estimator
from .tuning.tune import tune_mes
from .tuning.prior import tune_over_prior
from .interop.pycontrol import ErrorDynamics, control_initial_state, to_control
from . import library

__all__ = [
    "__version__",
    "EsiacError", "ModelError", "LinearizationError", "DesignError", "CodegenError", "SimulationError",
    "System", "MechanicalForm", "Parameters", "ModelFile", "load_model", "load_model_file",
    "Linearization", "LinearizationOptions", "AssumptionChecks", "linearize", "sample_domain",
    "ExplicitGains", "PoleGains", "LQRGains", "Gains", "design_gains",
    "Certificate", "error_matrices", "lyapunov_certificate",
    "Reference", "ReferenceModel", "build_reference",
    "Sign", "BoundaryLayer", "StateDependent", "Case1", "Case2", "Case3", "PhysicalParameters", "Controller",
    "build_controller",
    "ContinuousMES", "ContinuousMESGen", "DiscreteMES", "DiscreteMESGen", "FilteredMES", "NewtonMES", "MESModel",
    "build_mes",
    "QuadraticCost", "CustomCost", "CostModel", "build_cost",
    "Design", "DesignResult", "design",
    "Scenario", "IntegratorSpec", "MuJoCoPlant", "Claim", "ISSMargin", "InitialCost", "CostBelow", "CostDecrease",
    "CostBounded",
    "EstimateError", "TrackingErrorBelow", "simulate", "SimulationResult", "verify_design", "VerificationResult",
    "analyse_estimator", "tune_mes", "tune_over_prior", "library",
    "Campaign", "Uniform", "Normal", "TruncatedNormal", "Choice", "Grid",
    "to_control", "ErrorDynamics", "control_initial_state",
]
