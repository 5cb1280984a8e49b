"""Interoperation: a design handed to other tools.

pycontrol
    ``es.to_control``: the design as python-control systems (plant, controller, closed loop, discrete MES,
    error dynamics with the gains), the plant and initial state those of a scenario's run.

Takes a :class:`~esiac_sym.synthesis.pipeline.DesignResult` (and a scenario); returns the other tool's
objects. May import the model, design and verification stages; nothing of the package imports it but
the package root.
"""

__all__: list = []
