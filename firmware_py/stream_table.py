"""Latest accepted message per stream, with validity (opendbc's rule: invalid after N missed periods).

Time is the node's cycle number, given by the caller. Only accepted frames reach `update`, so a
frame that failed validation changes nothing here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class Entry(Generic[T]):
    message: T
    cycle: int
    t_s: float


@dataclass
class StreamTable(Generic[T]):
    valid_for_cycles: int
    _entries: dict[int, Entry[T]] = field(default_factory=dict)
    invalidations: int = 0  # streams that went invalid (counted once per outage)
    _stale: set[int] = field(default_factory=set)

    def update(self, key: int, message: T, cycle: int, t_s: float) -> None:
        self._entries[key] = Entry(message, cycle, t_s)
        self._stale.discard(key)

    def get(self, key: int, cycle: int) -> T | None:
        entry = self._entries.get(key)
        return entry.message if entry is not None and self._fresh(entry, cycle) else None

    def valid(self, cycle: int) -> dict[int, T]:
        """The valid streams at `cycle`; counts streams that just went invalid."""
        out: dict[int, T] = {}
        for key, entry in self._entries.items():
            if self._fresh(entry, cycle):
                out[key] = entry.message
            elif key not in self._stale:
                self._stale.add(key)
                self.invalidations += 1
        return out

    def last_cycle(self, key: int) -> int | None:
        """The cycle of the stream's last accepted message (None if never seen); no side effect."""
        entry = self._entries.get(key)
        return entry.cycle if entry is not None else None

    def stream_keys(self) -> list[int]:
        return list(self._entries)

    def _fresh(self, entry: Entry[T], cycle: int) -> bool:
        return cycle - entry.cycle <= self.valid_for_cycles

    def __len__(self) -> int:
        return len(self._entries)
