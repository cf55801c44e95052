"""A one-writer, many-reader frame channel in shared memory: the newest frame, torn-read safe.

Camera frames (or any fixed-size-at-most payload: a detection record array) go from the process
that produces them to the node process that perceives them, without a copy through a pipe and
without blocking either side. Layout of the segment (`multiprocessing.shared_memory`):

    header (64 bytes): magic u64, slots u64, slot_bytes u64, frames_written u64, spare
    slot i (slots of them): seq u64, frame_no u64, t_s f64, length u64, payload[slot_bytes]

The writer fills slot ``frame_no % slots`` under a per-slot seqlock: it makes the slot's `seq` odd,
writes the payload and its frame number, timestamp and length, makes `seq` even again, and only
then publishes `frames_written`. A reader takes the newest slot, copies it, and keeps the copy only
if `seq` was even and unchanged around the copy (else it retries; a writer would have to lap the
whole ring during one copy to make a reader retry at all). Frame numbers are the writer's count
from 1: a reader that starts late simply gets the newest frame, and gaps in the numbers it sees are
the frames it skipped (`ShmFrameReader.skipped`).

Ordering: 8-byte aligned loads and stores are single instructions, and x86-64 (TSO) keeps stores in
program order and loads in program order, which is all a seqlock needs; Python offers no fences,
so on a weakly ordered CPU (ARM) the torn-read check would need them. Time is data: the writer
passes `t_s` (e.g. its `time.monotonic()`, which every process on one host shares).

The creator (`create_channel`) owns the segment and unlinks it (`unlink_channel`); writer and
readers attach by name. No process registers the segment with Python's resource tracker (Python
3.13's `track=False`, done by hand before it): before 3.13 every attach registered it, and the
first reader to exit would unlink it from under the others. The price: a creator killed before
`unlink_channel` leaves the segment in /dev/shm.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory
from typing import Any

import numpy as np

MAGIC = 0x55_4E_43_41_50_53_48_4D  # "UNCAPSHM"
HEADER_BYTES = 64
SLOT_HEADER_BYTES = 32
_SEQ, _FRAME, _T, _LEN = 0, 1, 2, 3  # u64 words in a slot header (t_s is stored as f64 bits)


class ShmChannelError(RuntimeError):
    """A segment that is missing, not a frame channel, or a payload that does not fit."""


@dataclass(frozen=True)
class Frame:
    frame_no: int  # the writer's count, from 1
    t_s: float  # the writer's timestamp
    data: bytes


def _segment_bytes(slots: int, slot_bytes: int) -> int:
    return HEADER_BYTES + slots * (SLOT_HEADER_BYTES + _round8(slot_bytes))


def _round8(n: int) -> int:
    return (n + 7) // 8 * 8


def _untracked(name: str, create: bool, size: int = 0) -> shared_memory.SharedMemory:
    if sys.version_info >= (3, 13):
        return shared_memory.SharedMemory(name=name, create=create, size=size, track=False)  # type: ignore[call-arg]
    register = resource_tracker.register
    resource_tracker.register = _no_register  # SharedMemory.__init__ calls it unconditionally before 3.13
    try:
        return shared_memory.SharedMemory(name=name, create=create, size=size)
    finally:
        resource_tracker.register = register


def _no_register(*_: Any) -> None:
    return None


def create_channel(name: str, slot_bytes: int, slots: int = 3) -> shared_memory.SharedMemory:
    """Create and initialise a channel; the caller keeps the handle and unlinks it at the end."""
    if slot_bytes < 1 or slots < 2:
        raise ShmChannelError(f"a channel needs slot_bytes >= 1 and slots >= 2, got {slot_bytes}, {slots}")
    shm = _untracked(name, True, _segment_bytes(slots, slot_bytes))
    header = np.ndarray((8,), dtype=np.uint64, buffer=shm.buf)
    header[:] = 0
    header[1], header[2] = slots, slot_bytes
    header[0] = MAGIC  # last: a reader that sees the magic sees the geometry
    del header
    return shm


def unlink_channel(shm: shared_memory.SharedMemory) -> None:
    shm.close()
    try:
        shared_memory._posixshmem.shm_unlink(shm._name)  # type: ignore[attr-defined]  # untracked: no unregister
    except FileNotFoundError:
        pass


class _Attached:
    def __init__(self, name: str) -> None:
        try:
            self._shm = _untracked(name, False)
        except FileNotFoundError:
            raise ShmChannelError(f"no shared-memory frame channel {name!r} (has its creator started?)") from None
        self.name = name
        header = np.ndarray((8,), dtype=np.uint64, buffer=self._shm.buf)
        if int(header[0]) != MAGIC:
            self._shm.close()
            raise ShmChannelError(f"shared memory {name!r} is not a frame channel (bad magic)")
        self.slots, self.slot_bytes = int(header[1]), int(header[2])
        self._header = header
        stride = SLOT_HEADER_BYTES + _round8(self.slot_bytes)
        self._meta = [np.ndarray((4,), dtype=np.uint64, buffer=self._shm.buf, offset=HEADER_BYTES + i * stride)
                      for i in range(self.slots)]
        self._t = [np.ndarray((1,), dtype=np.float64, buffer=self._shm.buf, offset=HEADER_BYTES + i * stride + 16)
                   for i in range(self.slots)]
        self._payload = [np.ndarray((self.slot_bytes,), dtype=np.uint8, buffer=self._shm.buf,
                                    offset=HEADER_BYTES + i * stride + SLOT_HEADER_BYTES) for i in range(self.slots)]

    @property
    def frames_written(self) -> int:
        return int(self._header[3])

    def close(self) -> None:
        del self._header, self._meta, self._t, self._payload  # views must go before the buffer closes
        self._shm.close()


class ShmFrameWriter(_Attached):
    """The one writer of a channel."""

    def write(self, data: bytes | bytearray | memoryview | np.ndarray, t_s: float) -> int:
        """Publish one frame; returns its frame number."""
        payload = (np.ascontiguousarray(data).reshape(-1).view(np.uint8) if isinstance(data, np.ndarray)
                   else np.frombuffer(data, dtype=np.uint8))
        if payload.size > self.slot_bytes:
            raise ShmChannelError(f"{self.name}: a {payload.size}-byte frame does not fit a {self.slot_bytes}-byte slot")
        frame_no = self.frames_written + 1
        slot = frame_no % self.slots
        meta = self._meta[slot]
        meta[_SEQ] += np.uint64(1)  # odd: being written
        self._payload[slot][:payload.size] = payload
        meta[_FRAME], meta[_LEN] = frame_no, payload.size
        self._t[slot][0] = t_s
        meta[_SEQ] += np.uint64(1)  # even: complete
        self._header[3] = frame_no  # published only once the slot is complete
        return frame_no


class ShmFrameReader(_Attached):
    """A reader: `latest()` is the newest complete frame; `read_new()` only one it has not seen."""

    def __init__(self, name: str, max_retries: int = 100) -> None:
        super().__init__(name)
        self.max_retries = max_retries
        self.last_frame_no = 0
        self.frames_read = 0
        self.skipped = 0  # frames written that this reader never got (it started late or fell behind)
        self.retries = 0  # copies thrown away because the writer was in the slot

    def latest(self) -> Frame | None:
        for _ in range(self.max_retries):
            n = self.frames_written
            if n == 0:
                return None
            slot = n % self.slots
            meta = self._meta[slot]
            seq = int(meta[_SEQ])
            if seq & 1:
                self.retries += 1
                continue
            frame_no, length, t_s = int(meta[_FRAME]), int(meta[_LEN]), float(self._t[slot][0])
            data = self._payload[slot][:length].tobytes()
            if int(meta[_SEQ]) != seq:  # the writer was in the slot during the copy: again
                self.retries += 1
                continue
            return Frame(frame_no, t_s, data)
        raise ShmChannelError(f"{self.name}: no consistent frame after {self.max_retries} tries")

    def read_new(self) -> Frame | None:
        frame = self.latest()
        if frame is None or frame.frame_no <= self.last_frame_no:
            return None
        self.skipped += frame.frame_no - self.last_frame_no - 1
        self.last_frame_no = frame.frame_no
        self.frames_read += 1
        return frame

    def stats(self) -> dict[str, int]:
        return {"frames_read": self.frames_read, "skipped": self.skipped, "retries": self.retries,
                "last_frame_no": self.last_frame_no}
