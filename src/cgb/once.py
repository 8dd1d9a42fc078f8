"""``OnceLRU``: a bounded cache whose entries are built once, also when many threads ask at once.

Its own module (no cgb imports) so that the worker cache, the methods' derived maps and the
oracle's evidence can all use it.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any


class OnceLRU(OrderedDict):
    """A thread-safe LRU dict of at most ``size`` entries whose values are built once per key.

    ``get_or(key, make)``: the value, built by the first thread that asks; threads
    asking for the same key meanwhile wait for it instead of building it again
    (sixteen episodes starting on one memory compute its free-space map once).
    ``on_evict`` releases what falls out (renderers hold GL memory).
    """

    def __init__(self, size: int, on_evict: Any = None) -> None:
        super().__init__()
        self.size, self.on_evict = size, on_evict
        self._lock = threading.Lock()
        self._building: dict[Any, threading.Event] = {}

    def get_or(self, key: Any, make: Any) -> Any:
        while True:
            with self._lock:
                if key in self:
                    self.move_to_end(key)
                    return self[key]
                ev = self._building.get(key)
                if ev is None:  # this thread builds it; others asking meanwhile wait
                    ev = self._building[key] = threading.Event()
                    break
            ev.wait()
        try:
            value = make()
        except BaseException:
            with self._lock:
                del self._building[key]
            ev.set()
            raise
        evicted = []
        with self._lock:
            self[key] = value
            del self._building[key]
            while len(self) > self.size:
                evicted.append(self.popitem(last=False)[1])
        ev.set()
        if self.on_evict is not None:
            for old in evicted:
                self.on_evict(old)
        return value
