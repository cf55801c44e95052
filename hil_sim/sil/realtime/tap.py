"""The parent's bus tap in a real-time run: one listening socket on every bus (the cooperation bus
and each CAV's vehicle bus), read in one thread with select(), each frame written to OUT/bus.log
(candump -L) the moment it arrives, stamped with the monotonic clock relative to the run's go time,
and the cooperation frames counted for bandwidth and bus load. A tap never sends."""

from __future__ import annotations

import select
import threading
import time
from typing import Any

import can

from firmware_py.can.busload import BusLoadMeter
from firmware_py.can.candump_log import CandumpWriter
from hil_sim.sil.realtime.buses import BusMap, fileno

V2X_NAME = "vcan0"


class BusTap:
    def __init__(self, buses: BusMap, writer: CandumpWriter) -> None:
        self.writer = writer
        self.taps: dict[str, can.BusABC] = {V2X_NAME: buses.open_cooperation(raw=True)}
        for address in buses.cavs:
            self.taps[f"veh{address}"] = buses.open_vehicle(address, raw=True)
        self._by_fd = {fileno(bus): (name, bus) for name, bus in self.taps.items()}
        self.t_ref = time.monotonic()  # moved to the go time once it is known
        self.meter = BusLoadMeter()
        self.v2x_frames = self.v2x_bytes = 0
        self.frames: dict[str, int] = {name: 0 for name in self.taps}
        self.senders: set[int] = set()  # source addresses seen on the cooperation bus
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bus-tap", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _loop(self) -> None:
        fds = list(self._by_fd)
        while not self._stop.is_set():
            ready, _, _ = select.select(fds, [], [], 0.05)
            for fd in ready:
                self._drain(*self._by_fd[fd])
        for name, bus in self.taps.items():  # what arrived after the last select
            self._drain(name, bus)

    def _drain(self, name: str, bus: can.BusABC) -> None:
        while (frame := bus.recv(timeout=0.0)) is not None:
            t = time.monotonic() - self.t_ref
            self.writer.write(t, name, frame)
            self.frames[name] += 1
            if name == V2X_NAME:
                self.v2x_frames += 1
                self.v2x_bytes += len(frame.data)
                self.senders.add(frame.arbitration_id & 0xFF)
                if t >= 0.0:
                    self.meter.add(t, frame.arbitration_id, bytes(frame.data), frame.is_extended_id, frame.is_fd,
                                   frame.bitrate_switch, "v2x")

    def stop(self, settle_s: float = 0.2) -> None:
        time.sleep(settle_s)  # frames still in flight on the sockets
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.writer.close()
        for bus in self.taps.values():
            bus.shutdown()

    def stats(self, t_end_s: float) -> dict[str, Any]:
        load = self.meter.report(t_start_s=0.0, t_end_s=max(t_end_s, 0.1))
        return {"v2x_frames": self.v2x_frames, "v2x_bytes": self.v2x_bytes, "frames_by_bus": dict(self.frames),
                "v2x_senders": sorted(self.senders), "bus_load_mean": load["load_mean_pct"],
                "bus_load_peak": load["load_peak_pct"]}
