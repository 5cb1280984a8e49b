"""The design stage's estimator: multiparametric extremum seeking (MES) and its averaged analysis.

mes
    the MES variants (eqs. ``mes``, ``esa_gen``, ``esa``; beyond the paper the filtered and Newton ES,
    ``FilteredMES``, ``NewtonMES``), their discrete steps and box bounds on the estimate.
frequencies
    the MES frequency conditions (continuous and sampled) and default frequencies.
averaging
    the averaged map of every MES variant: effective gains and their signs, convergence rate, stability bound.

Takes the design's ``mes=`` choice and the number of parameters; returns a ``MESModel``. May import what
the design stage may.
"""

__all__: list = []
