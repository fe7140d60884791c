"""Results the loop would otherwise compute again from the same inputs (issue 23, 'a loop that
costs minutes'): a run's steady observables, an emulator's fit to a family's design points, a
fit of a model to the data. Each is a pure function of its inputs, so it is kept per process
under a key made of those inputs themselves (array bytes, not names), and a later call with the
same inputs gets the same numbers without the work: a family whose points did not change since
the last scoring, the same data scored again (``reproduce`` on a store, the loop run twice in
one session). A bounded table: the oldest entries go first."""

from __future__ import annotations

import dataclasses
import hashlib
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def freeze(obj: Any) -> Any:
    """A hashable key equal for equal inputs: arrays by dtype, shape and bytes, mappings by
    sorted items, sequences item by item, dataclasses field by field; other objects as they are
    (numbers, strings, and objects compared by identity such as a fitted emulator)."""
    if isinstance(obj, np.ndarray):
        return ("nd", obj.dtype.str, obj.shape, hashlib.blake2b(np.ascontiguousarray(obj).tobytes(), digest_size=16).digest())
    if isinstance(obj, dict):
        return ("dict", tuple(sorted((k, freeze(v)) for k, v in obj.items())))
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(freeze(v) for v in obj))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__, tuple((f.name, freeze(getattr(obj, f.name))) for f in dataclasses.fields(obj)))
    if isinstance(obj, float):
        # Bit for bit (0.0 and -0.0 apart), and a nan equal to itself, which it is not as a float.
        return ("f", obj.hex())
    return obj


class Memo:
    """At most ``size`` results by key, least recently used dropped first."""

    def __init__(self, size: int):
        self.size = size
        self._table: OrderedDict[Any, Any] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key: Any, make: Callable[[], T]) -> T:
        if key in self._table:
            self._table.move_to_end(key)
            self.hits += 1
            return self._table[key]  # type: ignore[no-any-return]
        self.misses += 1
        value = make()
        self._table[key] = value
        if len(self._table) > self.size:
            self._table.popitem(last=False)
        return value

    def clear(self) -> None:
        self._table.clear()
        self.hits = self.misses = 0
