"""Verification stage: robustness campaigns, one scenario's learning run on many plants that are not the design model.

A campaign (:class:`Campaign`, declared in ``Design(campaigns=[...])``) names a
scenario and what varies per sample (``vary``, each entry a distribution of
:mod:`esiac_sym.verify.campaigns.distributions` or a number):

* ``"plant.<arg>"``: an argument of ``plant``, a function of keyword arguments
  (their defaults are the design model's values) returning the true plant's
  ``System``. The plant is built once with these arguments as CasADi symbols,
  so a sample changes numbers, not code; the controller stays the designed one;
* ``"delta"``: a constant true ``Delta`` (``n_params`` entries);
  ``"delta.<arg>"``: an argument of ``delta(t, **args)``, a family of ``Delta(t)``;
* ``"x0"``: the initial state; ``"dx0"``: an offset added to the scenario's ``x0``;
* ``"noise.J"``: the standard deviation of Gaussian noise added to each
  iteration's ``J`` before the MES sees it; ``"noise.x"`` (per state) and
  ``"noise.y"`` (per output, when ``y`` is a selection of states): Gaussian
  noise on the state the controller and the cost see, held over each sample
  interval of the cycle's grid (fixed-step RK4 scenarios).

Sample ``i`` draws its values from ``numpy.random.default_rng([seed, i])`` and
its noise from ``default_rng([seed, i, 1])``, and its run does not depend on
other samples: the results are the same whatever the engine, the workers and
the chunks (:mod:`esiac_sym.verify.campaigns.engines`).

The runs themselves: :mod:`esiac_sym.verify.campaigns.sample`.
"""

from __future__ import annotations

import inspect
import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from ...errors import DesignError
from .distributions import Distribution, Grid, as_distribution, grid_size
from ..scenario import Scenario

__all__ = ["Campaign", "Quantity", "sample_values", "campaign_quantities", "defaults"]

_KEY = re.compile(r"^(plant\.[A-Za-z_]\w*|delta(\.[A-Za-z_]\w*)?|x0|dx0|noise\.(J|x|y))$")
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Campaign:
    """A robustness campaign: ``samples`` runs of ``scenario`` with the quantities of ``vary`` drawn per sample.

    Parameters
    ----------
    scenario : str
        Name of a scenario of the design (its criteria decide pass or fail).
    samples : int, optional
        Number of samples (``--samples`` overrides it). Default: the size of the grid when ``vary`` has
        :class:`~esiac_sym.verify.campaigns.distributions.Grid` entries, else 100.
    seed : int
        Seed of the draws, ``>= 0`` (default 0): sample ``i`` draws from
        ``numpy.random.default_rng([seed, i])``.
    vary : dict
        Quantity -> distribution or number (see the module docstring for the keys).
    name : str, optional
        Default: the scenario's name. The report goes to ``reports/<model>/campaign_<name>/``.
    plant : callable, optional
        ``plant(**args) -> System`` (or an object with ``.system``): the true plant, the arguments'
        defaults being the design model's values. Needed for ``"plant.<arg>"`` keys.
    delta : callable, optional
        ``delta(t, **args) -> SX``: a family of true ``Delta(t)`` (defaults: the scenario's). Needed for
        ``"delta.<arg>"`` keys.
    threshold : float, optional
        Estimate error below which a sample counts as converged. Default: the scenario's
        ``EstimateError`` criterion's value (or its claim's).
    chunk_size : int, optional
        Samples per chunk (default: about 32 chunks of at most 64 samples, whatever the workers).
    description : str
        What the campaign asks, for the report (default ``""``).

    Raises
    ------
    DesignError
        An empty ``scenario``, a bad ``name``, ``samples``/``seed``/``chunk_size``
        not integers in range, a ``vary`` key that cannot be varied or a value
        that is not a distribution or a number, ``x0`` with ``dx0``, ``delta``
        with ``delta.<arg>``, ``plant.<arg>``/``delta.<arg>`` keys without
        their function, or a ``threshold`` that is not positive. Whether it
        fits the design (the scenario, the sizes) is checked when it runs.

    Examples
    --------
    A campaign is declared in the design and run by ``esiac-design model.py --campaign``:

    >>> import esiac_sym as es
    >>> camp = es.Campaign("unknown_load", samples=20,
    ...                    vary={"delta": es.Uniform(1.5, 2.5), "dx0": es.Normal(0.0, 0.01)})
    >>> camp.name, camp.sample_count(), camp.to_dict()["vary"]
    ('unknown_load', 20, {'delta': 'Uniform(1.5, 2.5)', 'dx0': 'Normal(0, std 0.01)'})
    >>> spec = es.Design(scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)], campaigns=[camp])
    >>> es.Campaign("unknown_load", name="loads", vary={"delta": es.Grid([1.0, 2.0, 3.0])}).sample_count()
    3
    >>> es.Campaign("unknown_load", vary={"gravity": 9.8})
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: Campaign unknown_load: cannot vary 'gravity'; the keys are plant.<arg>, ...
    """

    scenario: str
    samples: Optional[int] = None
    seed: int = 0
    vary: Mapping[str, Any] = field(default_factory=dict)
    name: Optional[str] = None
    plant: Optional[Callable] = field(default=None, repr=False)
    delta: Optional[Callable] = field(default=None, repr=False)
    threshold: Optional[float] = None
    chunk_size: Optional[int] = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, str) or not self.scenario:
            raise DesignError(f"Campaign scenario must be a scenario's name, got {self.scenario!r}")
        name = self.scenario if self.name is None else self.name
        if not isinstance(name, str) or not _NAME.match(name):
            raise DesignError(f"Campaign name must be letters, digits, '_', '.', '-', got {name!r}")
        object.__setattr__(self, "name", name)
        for what, v, lo in (("samples", self.samples, 1), ("seed", self.seed, 0), ("chunk_size", self.chunk_size, 1)):
            if (v is not None or what == "seed") and (isinstance(v, bool) or not isinstance(v, int) or v < lo):
                raise DesignError(f"Campaign {name}: {what} must be an integer >= {lo}, got {v!r}")
        if not isinstance(self.vary, Mapping):
            raise DesignError(f"Campaign {name}: vary must be a dict of quantity -> distribution, got "
                              f"{type(self.vary).__name__}")
        vary = {}
        for key, dist in self.vary.items():
            if not isinstance(key, str) or not _KEY.match(key):
                raise DesignError(f"Campaign {name}: cannot vary {key!r}; the keys are plant.<arg>, delta, "
                                  "delta.<arg>, x0, dx0, noise.J, noise.x, noise.y")
            vary[key] = as_distribution(dist, f"Campaign {name}: vary[{key!r}]")
        if "x0" in vary and "dx0" in vary:
            raise DesignError(f"Campaign {name}: vary x0 or dx0, not both")
        if "delta" in vary and any(k.startswith("delta.") for k in vary):
            raise DesignError(f"Campaign {name}: vary delta (a constant) or delta.<arg> (a family), not both")
        for prefix, fn in (("plant", self.plant), ("delta", self.delta)):
            if any(k.startswith(prefix + ".") for k in vary) and not callable(fn):
                raise DesignError(f"Campaign {name}: {prefix}.<arg> keys need Campaign({prefix}=a function of them)")
        object.__setattr__(self, "vary", vary)
        if self.threshold is not None and (isinstance(self.threshold, bool)
                                           or not isinstance(self.threshold, (int, float))
                                           or not math.isfinite(self.threshold) or self.threshold <= 0):
            raise DesignError(f"Campaign {name}: threshold must be a positive number, got {self.threshold!r}")

    @property
    def grid(self) -> int:
        """Points of the Cartesian product of the Grid entries (1 without any)."""
        return grid_size([d for d in self.vary.values() if isinstance(d, Grid)])

    def sample_count(self, override: Optional[int] = None) -> int:
        if override is not None:
            return int(override)
        if self.samples is not None:
            return self.samples
        return self.grid if self.grid > 1 else 100

    def to_dict(self) -> dict:
        return {"name": self.name, "scenario": self.scenario, "samples": self.samples, "seed": self.seed,
                "vary": {k: d.describe() for k, d in self.vary.items()}, "threshold": self.threshold,
                "chunk_size": self.chunk_size, "description": self.description}


@dataclass(frozen=True)
class Quantity:
    """One scalar varied quantity: its name (``plant.m1``, ``x0.q1``, ``delta[0]``), key and entry."""

    name: str
    key: str
    entry: int
    distribution: str
    nominal: Optional[float]
    unit: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def defaults(fn: Callable, what: str) -> Dict[str, Any]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        raise DesignError(f"{what}: cannot read its arguments") from None
    return {p.name: p.default for p in sig.parameters.values()
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def _vector_size(campaign: Campaign, key: str, dist: Distribution, size: int) -> int:
    s = dist.size()
    if s is not None and s != size:
        raise DesignError(f"Campaign {campaign.name}: vary[{key!r}] has {s} entries but {key} has {size}")
    return size


def campaign_quantities(campaign: Campaign, result, scenario: Scenario, x0: Sequence[float],
                        delta0: Optional[Sequence[float]]) -> List[Quantity]:
    """The scalar quantities of ``campaign`` in draw order, with their nominal values."""
    system = result.system
    n, npar = system.n, result.controller.n_params
    out: List[Quantity] = []
    plant_defaults = defaults(campaign.plant, f"Campaign {campaign.name}: plant") if campaign.plant else {}
    delta_defaults = defaults(campaign.delta, f"Campaign {campaign.name}: delta") if campaign.delta else {}
    for key, dist in campaign.vary.items():
        desc = dist.describe()
        if key.startswith(("plant.", "delta.")):
            prefix, arg = key.split(".", 1)
            args = plant_defaults if prefix == "plant" else delta_defaults
            if arg not in args or (prefix == "delta" and arg == list(args)[0]):
                raise DesignError(f"Campaign {campaign.name}: {prefix}() has no argument {arg!r} (it has "
                                  f"{', '.join(list(args)[1 if prefix == 'delta' else 0:]) or 'none'})")
            if dist.size() is not None:
                raise DesignError(f"Campaign {campaign.name}: vary[{key!r}] must be a scalar distribution")
            nom = args[arg]
            nom = float(nom) if isinstance(nom, (int, float)) and not isinstance(nom, bool) else None
            out.append(Quantity(key, key, 0, desc, nom))
        elif key in ("x0", "dx0"):
            _vector_size(campaign, key, dist, n)
            units = system.state_units or [""] * n
            for i, nm in enumerate(system.state_names):
                out.append(Quantity(f"{key}.{nm}", key, i, desc, float(x0[i]) if key == "x0" else 0.0, units[i] or ""))
        elif key == "delta":
            _vector_size(campaign, key, dist, npar)
            for i in range(npar):
                out.append(Quantity(f"delta[{i}]", key, i, desc, None if delta0 is None else float(delta0[i])))
        elif key == "noise.J":
            if dist.size() is not None:
                raise DesignError(f"Campaign {campaign.name}: vary['noise.J'] must be a scalar distribution (a std)")
            out.append(Quantity(key, key, 0, desc, 0.0))
        else:  # noise.x, noise.y
            names = system.state_names if key == "noise.x" else system.output_names
            _vector_size(campaign, key, dist, len(names))
            for i, nm in enumerate(names):
                out.append(Quantity(f"{key}.{nm}", key, i, desc, 0.0))
    return out


def sample_values(campaign: Campaign, index: int, sizes: Mapping[str, int]) -> Dict[str, np.ndarray]:
    """The values of sample ``index`` per key of ``vary`` (vectors of ``sizes[key]`` entries)."""
    rng = np.random.default_rng([campaign.seed, index])
    grids = [k for k, d in campaign.vary.items() if isinstance(d, Grid)]
    point, values = index % campaign.grid, {}
    gidx = {}
    for k in reversed(grids):  # the last grid varies fastest
        gidx[k] = point % campaign.vary[k].points
        point //= campaign.vary[k].points
    for key, dist in campaign.vary.items():
        size = sizes[key]
        v = dist.at(gidx[key], size) if isinstance(dist, Grid) else dist.draw(rng, size)
        v = np.asarray(v, dtype=float).ravel()
        values[key] = np.full(size, float(v[0])) if v.size == 1 and size > 1 else v
        if values[key].size != size:
            raise DesignError(f"Campaign {campaign.name}: vary[{key!r}] gave {values[key].size} values, "
                              f"expected {size}")
    return values
