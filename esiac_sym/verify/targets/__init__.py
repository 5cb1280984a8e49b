"""Verification, compiled targets: the generated C run against a plant, compared with the design.

sil
    software in the loop: the scenario's loop with the compiled C controller and MES.
sampled
    the sampled run: the compiled runtime with a zero-order hold at ``T_s``, replayed against the design.
mujoco
    the MuJoCo run: the compiled runtime on MuJoCo's state, compared per iteration with the sampled run.
replay
    the runtime replayed on recorded inputs on the host (the reference of processor in the loop).
pil/
    processor in the loop: the Cortex-M4F under QEMU (cross builds, runs, sizes, stack, instruction counts),
    its start-up code and counting plugin in ``pil/cortex_m/``.

Takes a design and a scenario (with its plant); returns result dataclasses with their ``to_dict()``.
May import the simulation core (:mod:`esiac_sym.verify.closed_loop`, ``simulate``, ``stiff``,
``scenario``), the plants folder and the codegen stage (one compiler: :mod:`esiac_sym.codegen.build`).
"""

__all__: list = []
