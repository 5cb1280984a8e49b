"""Stage 4, verification: closed-loop simulation of a design on its scenarios.

Takes a :class:`~esiac_sym.synthesis.pipeline.DesignResult` and its
:class:`~esiac_sym.verify.scenario.Scenario` objects; returns data only
(:class:`~esiac_sym.verify.run.VerificationResult`: per-scenario simulations,
metrics, criteria, claims and probes). Rendering it into tables, figures and
files is the report stage's job.

Modules
-------
scenario
    ``Scenario``, ``IntegratorSpec``, pass/fail criteria and paper claims.
plant
    the scenario's true plant when it is not the design model: a System checked against the design, described.
mujoco_plant
    ``MuJoCoPlant``: a MuJoCo model (URDF or MJCF) as the plant, loaded, mapped to the design's joints and checked.
mujoco_run
    the MuJoCo run with the compiled runtime, compared per iteration with the CasADi sampled run.
pycontrol
    the design as python-control systems (``es.to_control``): plant (a scenario's true plant, the simulator's),
    controller, closed loop, discrete MES, error dynamics with the gains.
closed_loop
    the closed loop of plant, controller and cost as CasADi expressions.
simulate
    the learning iterations: one integrator per scenario, the MES between cycles, faults.
stiff
    the set-valued (implicit) step of a loop that switches with the exact sign, extrapolated.
jit
    closed loops compiled to C once: a compile cache keyed by the generated source.
sil
    software in the loop: the same loop with the compiled C controller and MES.
sampled
    the sampled run: the compiled runtime with a zero-order hold at T_s, replayed against the design.
target
    the runtime replayed on recorded inputs, on the host and on the Cortex-M4F (processor in the loop).
pil
    Cortex-M4F under QEMU: cross builds, semihosting runs, sizes, stack, instruction counts.
run
    :func:`~esiac_sym.verify.run.verify_scenarios`: simulate, then check the ISS certificate, criteria and claims.
distributions
    the distributions a campaign draws from (uniform, normal, truncated normal, choice, grid).
campaign
    ``Campaign``: what a robustness campaign varies (plant, Delta, x0, noise) and each sample's values.
campaign_run
    the campaign's runner, built once per worker: one scenario's learning run per sample, its record.
engines
    a campaign's chunks on local processes or a Dask cluster, stored as they arrive, resumable.

May import: :mod:`esiac_sym.errors`, :mod:`esiac_sym.version`, :mod:`esiac_sym.artifacts`,
the model, design (``synthesis``) and codegen stages; never report.
"""
