"""Stage 4, verification: closed-loop simulation of a design on its scenarios.

Takes a :class:`~esiac_sym.synthesis.pipeline.DesignResult` and its
:class:`~esiac_sym.verify.scenario.Scenario` objects; returns data only
(:class:`~esiac_sym.verify.verification.VerificationResult`: per-scenario simulations,
metrics, criteria, claims and probes). Rendering it into tables, figures and
files is the report stage's job.

The simulation core is here; each further concern has a folder:

scenario
    ``Scenario``, ``IntegratorSpec``, pass/fail criteria and paper claims.
closed_loop
    the closed loop of plant, controller and cost as CasADi expressions.
simulate
    the learning iterations: one integrator per scenario, the MES between cycles, faults.
stiff
    the set-valued (implicit) step of a loop that switches with the exact sign, extrapolated.
verification
    :func:`~esiac_sym.verify.verification.verify_scenarios`: simulate, then check the ISS certificate,
    criteria and claims.
plants/
    a scenario's true plant when it is not the design model: another System, or MuJoCo.
targets/
    the generated C against a plant: software in the loop, the sampled runtime, the MuJoCo run, the host
    replay and processor in the loop (``targets/pil/``, with the Cortex-M4F start-up in ``cortex_m/``).
campaigns/
    robustness campaigns: the spec, distributions, one sample's run, the engines, the statistics.

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.artifacts`,
:mod:`esiac_sym.numbers`, the model, design (``synthesis``) and codegen stages; never report,
tuning, interop or the workflow.
"""
