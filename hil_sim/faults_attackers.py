"""Attacker nodes and node killing for fault-injection runs.

Each attacker is a small object the simulator steps once per cycle with its own bus handle on the
cooperation channel and the simulated time: `attacker.step(bus, t_s)`. It reads what it can hear
(every attacker drains its receive queue, so a virtual bus does not grow without end), sends what
it claims, and counts both. Give each attacker its own bus handle: two readers of one handle would
steal each other's frames.

* `BabblingNode`: floods high-priority frames (29-bit ID 0x0 by default, random payload), N a cycle.
* `Spoofer`: frames with another node's source address, built from a message factory (say a phantom
  BARE, or a phantom OBJECT_REPORT of a car standing where the ego wants to merge), either with no MAC (zero trailer) or with the last trailer it captured
  from the victim (an old MAC). It continues the victim's rolling counter, so without authentication
  the codec takes its frames and the victim's next one looks like a repeat.
* `Replayer`: captures frames (optionally of one source or some message types) and sends them again,
  unchanged, `delay_s` later.
* `kill_process` / `kill_pid` / `NodeKiller`: SIGKILL a node process mid-run, only one the caller
  started (a Popen or multiprocessing handle, or a PID in the caller's own list of started PIDs).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import random
import signal
import subprocess
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from firmware_py.can.codec import Codec
from firmware_py.can.ids import BROADCAST, MESSAGE_KEY_MASK
from firmware_py.can.messages import (
    CLASSES,
    Bare,
    CooperationMessage,
    ObjectReport,
    ReportedObject,
)
from firmware_py.can.rejection import Rejection
from firmware_py.can.secoc import trailer_layouts
from hil_sim.faults import copy_frame


class Attacker(Protocol):
    name: str

    def step(self, bus: can.BusABC, t_s: float) -> None: ...

    def stats(self) -> dict[str, Any]: ...


def _drain(bus: can.BusABC) -> Iterable[can.Message]:
    while (msg := bus.recv(timeout=0.0)) is not None:
        yield msg


def _send(bus: can.BusABC, frame: can.Message, counts: collections.Counter[str]) -> None:
    try:
        bus.send(frame)
        counts["sent"] += 1
    except (can.CanError, OSError):
        counts["send_errors"] += 1


@dataclass
class BabblingNode:
    per_cycle: int = 100
    arbitration_id: int = 0x0
    extended: bool = True
    length: int = 64
    seed: int = 0
    name: str = "babbler"
    counts: collections.Counter[str] = field(default_factory=collections.Counter)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def step(self, bus: can.BusABC, t_s: float, n: int | None = None) -> None:
        """One cycle's `per_cycle` frames, or `n` of them (the real-time SIL spreads a cycle's over it)."""
        self.counts["heard"] += sum(1 for _ in _drain(bus))
        for _ in range(self.per_cycle if n is None else n):
            payload = self._rng.getrandbits(8 * self.length).to_bytes(self.length, "little")
            _send(bus, can.Message(arbitration_id=self.arbitration_id, is_extended_id=self.extended, is_fd=True,
                                   bitrate_switch=True, data=payload), self.counts)

    def stats(self) -> dict[str, Any]:
        return {"kind": "babbler", "per_cycle": self.per_cycle, "arbitration_id": self.arbitration_id, **self.counts}


MessageFactory = Callable[[float], CooperationMessage]  # simulated time -> the message to send (any source)


def phantom_bare(x_m: float, y_m: float, heading_rad: float = 0.0, speed_mps: float = 0.0) -> MessageFactory:
    """A BARE of a vehicle standing (or driving) where there is none."""
    return lambda t_s: Bare(source=0, x_m=x_m, y_m=y_m, heading_rad=heading_rad, speed_mps=speed_mps)


def phantom_object(x_m: float, y_m: float, heading_rad: float = 0.0, speed_mps: float = 0.0, length_m: float = 4.5,
                   width_m: float = 1.8, kind: str = "car", u_p: float = 0.05, object_id: int = 200,
                   destination: int = BROADCAST, start_s: float = 0.0) -> MessageFactory:
    """An OBJECT_REPORT of a road user that is not there (a car standing in the lane the ego wants, say),
    confident (low u_p) and fresh; with speed it moves along its heading from (x_m, y_m) at `start_s`."""
    if kind not in CLASSES:
        raise ValueError(f"phantom object kind {kind!r}: choose one of {', '.join(CLASSES)}")
    conf = tuple(1.0 - u_p if c == kind else u_p / (len(CLASSES) - 1) for c in CLASSES)

    def make(t_s: float) -> CooperationMessage:
        dt = max(t_s - start_s, 0.0)
        obj = ReportedObject(object_id=object_id, class_conf=conf, u_p=u_p,  # type: ignore[arg-type]
                             x_m=x_m + speed_mps * dt * math.cos(heading_rad),
                             y_m=y_m + speed_mps * dt * math.sin(heading_rad), length_m=length_m, width_m=width_m,
                             yaw_rad=heading_rad, speed_mps=speed_mps, age_s=0.0)
        return ObjectReport(source=0, destination=destination, objects=(obj,))
    return make


@dataclass
class Spoofer:
    victim: int
    make_message: MessageFactory
    codec: Codec
    mode: str = "no_mac"  # "no_mac": zero trailer; "old_mac": the victim's last captured trailer
    per_cycle: int = 1
    start_s: float = 0.0
    name: str = "spoofer"
    counts: collections.Counter[str] = field(default_factory=collections.Counter)

    def __post_init__(self) -> None:
        if self.mode not in ("no_mac", "old_mac"):
            raise ValueError(f"spoofer mode {self.mode!r}: choose no_mac or old_mac")
        self._layouts = trailer_layouts(self.codec.v2x_db)
        self._counter: dict[int, int] = {}  # message key -> the victim's last counter
        self._trailer: dict[int, bytes] = {}  # message key -> the victim's last trailer bytes

    def step(self, bus: can.BusABC, t_s: float) -> None:
        for frame in _drain(bus):
            self._observe(frame)
        if t_s < self.start_s:
            return
        for _ in range(self.per_cycle):
            msg = self.make_message(t_s)
            key = self.codec.dbc_message(type(msg)).frame_id & MESSAGE_KEY_MASK
            if self.mode == "old_mac" and key not in self._trailer:
                self.counts["waiting_for_capture"] += 1
                continue
            counter = (self._counter.get(key, -1) + 1) % 256
            self._counter[key] = counter
            frame = self.codec.encode(dataclasses.replace(msg, source=self.victim, counter=counter))
            if self.mode == "old_mac":
                layout = self._layouts[key]
                frame.data[layout.payload_end:] = self._trailer[key]
            _send(bus, frame, self.counts)

    def _observe(self, frame: can.Message) -> None:
        if not frame.is_extended_id or frame.arbitration_id & 0xFF != self.victim:
            return
        key = frame.arbitration_id & MESSAGE_KEY_MASK
        layout = self._layouts.get(key)
        if layout is None or len(frame.data) != layout.length:
            return
        decoded = self.codec.decode_frame(frame)
        if isinstance(decoded, Rejection):
            return
        self.counts["captured"] += 1
        self._counter[key] = decoded.counter
        self._trailer[key] = bytes(frame.data[layout.payload_end:])

    def stats(self) -> dict[str, Any]:
        return {"kind": "spoofer", "victim": self.victim, "mode": self.mode, **self.counts}


@dataclass
class Replayer:
    delay_s: float = 1.0
    source: int | None = None  # replay only this sender's frames
    message_keys: Collection[int] | None = None  # replay only these message keys (ID & 0x1FFF0000)
    max_frames: int = 10_000  # capture buffer; the oldest are forgotten beyond it
    name: str = "replayer"
    counts: collections.Counter[str] = field(default_factory=collections.Counter)

    def __post_init__(self) -> None:
        self._buffer: collections.deque[tuple[float, can.Message]] = collections.deque()

    def step(self, bus: can.BusABC, t_s: float) -> None:
        for frame in _drain(bus):
            if self._wanted(frame):
                if len(self._buffer) >= self.max_frames:
                    self._buffer.popleft()
                    self.counts["forgotten"] += 1
                self._buffer.append((t_s, copy_frame(frame)))
                self.counts["captured"] += 1
        while self._buffer and self._buffer[0][0] + self.delay_s <= t_s:
            _send(bus, self._buffer.popleft()[1], self.counts)

    def _wanted(self, frame: can.Message) -> bool:
        if not frame.is_extended_id:
            return False
        if self.source is not None and frame.arbitration_id & 0xFF != self.source:
            return False
        return self.message_keys is None or frame.arbitration_id & MESSAGE_KEY_MASK in self.message_keys

    def stats(self) -> dict[str, Any]:
        return {"kind": "replayer", "delay_s": self.delay_s, "source": self.source, "buffered": len(self._buffer),
                **self.counts}


# --- killing a node process ---------------------------------------------------------------------
@dataclass(frozen=True)
class KillRecord:
    pid: int
    t_s: float | None
    exit_code: int | None  # -9 once reaped; None if it could not be reaped in time


def kill_pid(pid: int, started_pids: Collection[int]) -> None:
    """SIGKILL `pid`, which must be one of the PIDs the caller itself started."""
    if pid not in started_pids:
        raise PermissionError(f"PID {pid} is not one of the processes this run started; refusing to kill it")
    os.kill(pid, signal.SIGKILL)


def kill_process(process: subprocess.Popen | Any, t_s: float | None = None, *, wait_s: float = 5.0) -> KillRecord:
    """SIGKILL a node process the caller started (a subprocess.Popen or a multiprocessing.Process) and reap it."""
    pid = process.pid
    if pid is None:
        raise ValueError("the process has not started")
    if isinstance(process, subprocess.Popen):
        if process.poll() is None:
            process.kill()  # SIGKILL on POSIX
        try:
            code: int | None = process.wait(wait_s)
        except subprocess.TimeoutExpired:
            code = None
    else:  # multiprocessing.Process
        if process.is_alive():
            process.kill()
        process.join(wait_s)
        code = process.exitcode
    return KillRecord(pid, t_s, code)


@dataclass
class NodeKiller:
    """Kills registered node processes at given simulated times; steps like an attacker (bus unused)."""

    name: str = "killer"
    _due: list[tuple[float, str, Any]] = field(default_factory=list)
    killed: list[dict[str, Any]] = field(default_factory=list)

    def schedule(self, label: str, process: Any, at_s: float) -> None:
        self._due.append((at_s, label, process))
        self._due.sort(key=lambda d: d[0])

    def step(self, bus: can.BusABC | None, t_s: float) -> None:
        while self._due and self._due[0][0] <= t_s:
            _, label, process = self._due.pop(0)
            record = kill_process(process, t_s)
            self.killed.append({"node": label, "pid": record.pid, "t_s": t_s, "exit_code": record.exit_code})

    def stats(self) -> dict[str, Any]:
        return {"kind": "killer", "killed": list(self.killed), "scheduled": len(self._due)}
