"""Processor in the loop: the embedded runtime on a Cortex-M4F model (QEMU's mps2-an386).

qemu
    the cross toolchain (arm-none-eabi-gcc, newlib nano), builds with the start-up code of ``cortex_m/``,
    semihosting runs, sizes, stack use and exact instruction counts (QEMU's TCG plugin, ``cortex_m/``).
measure
    :func:`~esiac_sym.verify.targets.pil.measure.pil_report`: the runtime on recorded inputs on the target
    against the host build, with sizes, stack and instructions per step.

The rendering is :mod:`esiac_sym.report.pil`; the command line's ``--pil`` runs
:func:`esiac_sym.workflow.stages.run_pil`.
"""

__all__: list = []
