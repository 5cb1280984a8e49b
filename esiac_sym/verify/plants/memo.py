"""Values made from an object once, kept by the object's identity: :class:`OwnedCache`.

A design's variants (:func:`esiac_sym.verify.closed_loop.scenario_design`) and a MuJoCo payload's CasADi twin
(:mod:`esiac_sym.verify.plants.model_plant`) are built from a design result that has no equality of its own (it
holds CasADi expressions). The cache keys them by the owner's ``id`` and holds the owner with the value, so the id
cannot be reused by another object while the entry lives; the newest ``size`` entries are kept.
"""

from __future__ import annotations

import collections
from typing import Any, Callable, Hashable

__all__ = ["OwnedCache"]


class OwnedCache:
    """``get(owner, key, make)``: ``make()`` once per ``(owner, key)``, the newest ``size`` kept (least recently used
    out first)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._entries: "collections.OrderedDict" = collections.OrderedDict()

    def get(self, owner: Any, key: Hashable, make: Callable[[], Any]) -> Any:
        k = (id(owner), key)
        hit = self._entries.get(k)
        if hit is not None and hit[0] is owner:
            self._entries.move_to_end(k)
            return hit[1]
        value = make()
        self._entries[k] = (owner, value)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return value
