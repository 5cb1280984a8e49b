"""Verification stage: the true plant of a scenario when it is not the design model (``Scenario(plant=...)``).

* ``plant=None`` (default): the design model, as before.
* ``plant=System``: another model of the same robot (other link parameters,
  another URDF: a model mismatch). It must have the design model's ``n``,
  ``m``, ``p`` and state, input and output names (the report labels its
  signals with them); :func:`true_plant` checks it once, early. Every CasADi
  run of the scenario (continuous-time, software in the loop, sampled, the
  probes, a campaign that does not vary the plant itself) then integrates it
  through :func:`esiac_sym.verify.closed_loop.build_closed_loop`, the path of
  the campaigns' true plants: its ``f`` and ``g``, and the scenario's matched
  uncertainty ``g A^+ Delta b`` with its own decoupling matrix ``A``. A System
  whose ``f`` and ``g`` evaluate by the same operations as the design model's
  (the same construction, another name) is the design model: the run is the
  default run, bit for bit.
* ``plant=MuJoCoPlant``: the CasADi runs integrate the design model (with a ``payload``: the design model
  carrying it, its declared payload parameter at the plant's mass); the MuJoCo
  run (:mod:`esiac_sym.verify.targets.mujoco`) steps the physics engine.

:func:`plant_info` describes the plant for the report (:class:`PlantInfo`),
with the largest relative difference of ``f`` and ``g`` from the design model
at sampled states of the domain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import casadi as ca
import numpy as np

from ...errors import DesignError
from ...model.parameters import system_at
from ...model.system import System
from .memo import OwnedCache
from .mujoco import MuJoCoPlant
from ...synthesis.lie import LinearizationOptions, sample_domain

__all__ = ["PlantInfo", "true_plant", "plant_info", "same_expressions", "model_difference", "DIFFERENCE_STATES"]

#: States of the domain at which a System plant is compared with the design model.
DIFFERENCE_STATES = 32


@dataclass(frozen=True)
class PlantInfo:
    """What a scenario's plant is, for the report.

    ``kind`` is ``"system"`` or ``"mujoco"``; ``description`` says it in words (no numbers);
    ``difference`` (System plants) the largest of
    ``|f_plant - f| / max(1, |f|)`` and the same for ``g``, entry by entry, over
    :data:`DIFFERENCE_STATES` states of the design model's domain; ``same_as_design``: its ``f`` and
    ``g`` evaluate by the design model's operations (the run is the design model's).
    """

    kind: str
    name: str
    description: str
    difference: Optional[float] = None
    same_as_design: bool = False

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _algorithm(system: System) -> bytes:
    return ca.Function("plant", [system.x], [ca.vec(system.f), ca.vec(system.g)]).serialize()


def same_expressions(a: System, b: System) -> bool:
    """Do ``a`` and ``b`` evaluate ``f`` and ``g`` by the same operations (symbols and names apart)?"""
    return a is b or (a.n == b.n and a.p == b.p and _algorithm(a) == _algorithm(b))


def _check(result, scenario, plant: System) -> None:
    d, where = result.system, f"scenario {scenario.name}: plant {plant.name}"
    for what, a, b in (("states", plant.n, d.n), ("inputs", plant.p, d.p), ("outputs", plant.m, d.m)):
        if a != b:
            raise DesignError(f"{where} has {a} {what} but the design model {d.name} has {b}")
    for what in ("state_names", "input_names", "output_names"):
        a, b = getattr(plant, what), getattr(d, what)
        if tuple(a) != tuple(b):
            raise DesignError(f"{where} has {what.replace('_', ' ')} {', '.join(a)} but the design model {d.name} has "
                              f"{', '.join(b)}")


def true_plant(result, scenario) -> Optional[System]:
    """The System the scenario's CasADi runs integrate instead of the design model; None for the design model.

    None also for a MuJoCo plant without a payload (the CasADi runs integrate the design model; with one, the
    design model carrying it) and for a System with the design model's operations (:func:`same_expressions`).

    Raises
    ------
    DesignError
        The plant's ``n``, ``m``, ``p`` or state, input or output names differ from the design model's.
    """
    plant = getattr(scenario, "plant", None)
    if isinstance(plant, MuJoCoPlant) and plant.payload is not None:
        plant = _payload_twin(result, scenario, plant)
    if not isinstance(plant, System):
        return None
    _check(result, scenario, plant)
    return None if same_expressions(plant, result.system) else plant


#: the twins built so far, per design model and payload mass
_TWINS = OwnedCache(16)


def _payload_twin(result, scenario, plant) -> System:
    """The design model carrying a MuJoCo plant's payload (its declared payload parameter at the plant's mass): what
    the scenario's CasADi runs integrate beside MuJoCo."""
    s, pl = result.system, plant.payload
    src = None if s.parameters is None else s.parameters.source
    same = src is not None and (src.link, src.offset, src.inertia) == (pl.link, pl.offset, pl.inertia)
    if not same or s.parameters.k != 1:
        raise DesignError(f"scenario {scenario.name}: MuJoCoPlant payload on {pl.link!r} at offset {list(pl.offset)}: the "
                          "CasADi runs beside MuJoCo need that payload declared on the design model "
                          f"(from_urdf(..., payload=es.library.Payload({pl.link!r}, mass=(lower, upper), "
                          "offset=...)))")
    return _TWINS.get(s, float(pl.mass), lambda: system_at(s, [pl.mass], name=f"{s.name}_{pl.name}"))


def model_difference(result, plant: System) -> float:
    """Largest relative difference of ``f`` and ``g`` between ``plant`` and the design model (see PlantInfo)."""
    d = result.system
    X = sample_domain(*d.domain, LinearizationOptions(random_points=DIFFERENCE_STATES, grid_points=1, max_corners=1,
                                                      seed=3))[:, -DIFFERENCE_STATES:]
    true = ca.Function("true", [plant.x], [ca.vec(plant.f), ca.vec(plant.g)]).map(X.shape[1])
    model = ca.Function("model", [d.x], [ca.vec(d.f), ca.vec(d.g)]).map(X.shape[1])
    worst = 0.0
    for a, b in zip(true(X), model(X)):
        a, b = np.array(a), np.array(b)
        worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)), initial=0.0)))
    return worst


def plant_info(result, scenario) -> Optional[PlantInfo]:
    """The scenario's plant described for the report; None for the design model (``plant=None``)."""
    plant = getattr(scenario, "plant", None)
    if plant is None:
        return None
    if not isinstance(plant, System):
        pl = plant.payload
        carried = "" if pl is None else (f" carrying a {pl.mass:g} kg payload on {pl.link} at {list(pl.offset)} m")
        model = "the design model" + ("" if pl is None else " carrying the same payload")
        return PlantInfo(kind="mujoco", name=plant.path,
                         description=f"MuJoCo model {plant.path}{carried} (the CasADi runs integrate {model}; the "
                                     "MuJoCo run is compared with the sampled run)")
    _check(result, scenario, plant)
    if same_expressions(plant, result.system):
        return PlantInfo(kind="system", name=plant.name, difference=0.0, same_as_design=True,
                         description=f"System {plant.name}, the design model's expressions: the design model")
    diff = model_difference(result, plant)
    return PlantInfo(kind="system", name=plant.name, difference=diff,
                     description=f"System {plant.name}, not the design model (model mismatch), with the scenario's "
                                 "uncertainty matched through its own decoupling matrix")
