"""Stage 2, the design (controller synthesis): from a model to the controller, the estimator and the cost.

Takes a :class:`~esiac_sym.model.system.System` and the user's
:class:`~esiac_sym.synthesis.pipeline.Design` choices; returns a frozen
:class:`~esiac_sym.synthesis.pipeline.DesignResult` whose parts are CasADi
functions and small frozen dataclasses (each with ``to_dict()``).

Modules, in pipeline order
--------------------------
sampling
    ``LinearizationOptions``, the deterministic samples of the domain and numeric evaluation on them.
smoothness
    Assumption 1 on the domain: non-smooth or singular operations of ``f``, ``g``, ``h``, finiteness.
lie
    vector relative degree, ``A(xi)``, ``b(xi)`` by Lie derivatives; the paper's assumptions on the domain.
gains
    Hurwitz gains of the error dynamics (explicit, poles, LQR).
lyapunov
    ``P`` of ``At' P + P At = -I`` (eq. ``lyap``) and the ISS certificate.
reference
    the reference ``yd(t)`` and its derivatives (symbolic or supplied at run time).
robust
    the nominal and robust ISS controllers (Sec. 3, Sec. 4 cases 1, 2, 3).
estimator/
    the multiparametric extremum-seeking estimators (eqs. ``mes``, ``esa_gen``, ``esa``; beyond the paper the
    filtered and Newton ES), their frequency conditions and their averaged map.
cost
    the learning cost ``J`` (eq. ``cost``) and custom costs.
pipeline
    ``Design``, ``DesignResult`` and :func:`~esiac_sym.synthesis.pipeline.design`, which runs the steps above.
summary
    the human-readable design summary.

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.artifacts`
and the model stage; never codegen, verify or report.

The folder is named ``synthesis`` (controller synthesis), not ``design``, because
``esiac_sym.design`` is the public function :func:`esiac_sym.design`: a package of
that name would make ``import esiac_sym.design.lie`` fail.
"""
