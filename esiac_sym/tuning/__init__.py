"""Estimator analysis and tuning: what the model says about the MES on a scenario.

Takes a :class:`~esiac_sym.synthesis.pipeline.DesignResult` and a
:class:`~esiac_sym.verify.scenario.Scenario`; returns data only: the cycle
cost as a function of a constant estimate with its derivatives, the
identifiability of the parameters and the cost assumption of the paper's
lemmas (:class:`~esiac_sym.tuning.identifiability.EstimatorAnalysis`), and a
tuned estimator with its prediction and its check in simulation
(:class:`~esiac_sym.tuning.tune.MESTuning`).

Modules
-------
landscape
    ``J(Delta_hat)`` for a constant estimate, gradient and Hessian (CasADi sensitivities, or central differences).
identifiability
    the Hessian and sensitivity Gram matrix at the true ``Delta``, the local minimizer, the averaged prediction.
tune
    :func:`~esiac_sym.tuning.tune.tune_mes`: amplitudes, gains and frequencies from the Hessian and the averaged map.
prior
    :func:`~esiac_sym.tuning.prior.tune_over_prior`: a filtered ES for every plant a PhysicalParameters prior
    allows, judged on plants drawn from it (not at a scenario's true values).

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.artifacts`,
the model, design (``synthesis``), codegen and verify stages; never report.
"""

from .landscape import CostDerivatives, CycleCost
from .identifiability import EstimatorAnalysis, PointAnalysis, analyse_estimator
from .tune import MESTuning, tune_mes
from .prior import PriorTuning, tune_over_prior

__all__ = ["CostDerivatives", "CycleCost", "EstimatorAnalysis", "PointAnalysis", "analyse_estimator", "MESTuning",
           "tune_mes", "PriorTuning", "tune_over_prior"]
