"""Verification, plants: the true plant of a scenario when it is not the design model.

model_plant
    another :class:`~esiac_sym.model.system.System` of the same robot (model mismatch), checked against the
    design model and described.
mujoco
    ``MuJoCoPlant``: a MuJoCo model (URDF or MJCF) as the plant, loaded, mapped to the design's joints and
    checked against the design model.
memo
    ``OwnedCache``: what is built once from a design (a MuJoCo payload's CasADi twin here, a scenario's variant
    design in :mod:`esiac_sym.verify.closed_loop`), kept by the design's identity.

Takes a scenario's ``plant=``; returns checked plant descriptions that the closed loop
(:mod:`esiac_sym.verify.closed_loop`) and the targets integrate. May import what the verification stage
may, but not its other folders.
"""

__all__: list = []
