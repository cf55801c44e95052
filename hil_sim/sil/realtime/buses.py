"""Which physical bus each logical bus of a real-time run is, and how each process opens its end.

A run has one cooperation bus (every node, V2X DBC, 29-bit ids carrying source and destination)
and one vehicle bus per CAV (dbc/vehicle.dbc: EGO_STATE 0x100, EGO_GOAL 0x101 from the world,
VEHICLE_COMMAND 0x200 from the node). The vehicle frames carry no address, so the vehicle buses
cannot share a wire: each CAV gets a bus of its own, as each car has its own powertrain CAN.

| interface | cooperation bus | CAV k's vehicle bus (k = 1..N, in the scenario's CAV order) |
|---|---|---|
| `udp_multicast` | group `--channel` (default 239.74.163.2), UDP port 43113 | the same group, port 43113 + k |
| `socketcan` | `--channel` (default vcan0) | `vcan<k>` (create with vcan_setup/setup_vcan.sh vcan<k>) |

Why ports and not more groups for udp_multicast: python-can binds its socket to the port on any
address, and Linux hands a socket bound to INADDR_ANY every group that any socket on the host
joined (IP_MULTICAST_ALL), so two groups on one port would be one bus. Ports separate them.

The log names are the lock-step SIL's (`vcan0`, `veh<address>`), so `uncap replay` and
`uncap decode` read a real-time bus.log as they read a lock-step one; run.json records the
physical channel behind each name.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from firmware_py.can.bus import (
    DEFAULT_MULTICAST_GROUP,
    BusUnavailable,
    OwnFrameFilter,
    open_bus,
)

BASE_PORT = 43113  # python-can's udp_multicast default
REALTIME_INTERFACES = ("udp_multicast", "socketcan")


@dataclass(frozen=True)
class BusMap:
    interface: str
    channel: str  # the cooperation bus
    cavs: tuple[int, ...]  # CAV addresses, in order: the k-th (from 1) gets vehicle bus k

    def __post_init__(self) -> None:
        if self.interface not in REALTIME_INTERFACES:
            raise ValueError(f"real-time runs need a bus between processes: {' or '.join(REALTIME_INTERFACES)}, "
                             f"not {self.interface!r}")

    @classmethod
    def default(cls, interface: str, channel: str | None, cavs: tuple[int, ...]) -> BusMap:
        return cls(interface, channel or (DEFAULT_MULTICAST_GROUP if interface == "udp_multicast" else "vcan0"), cavs)

    def _k(self, address: int) -> int:
        try:
            return self.cavs.index(address) + 1
        except ValueError:
            raise ValueError(f"CAV {address} is not in this run (CAVs: {self.cavs})") from None

    def vehicle_channel(self, address: int) -> str:
        """The physical channel of CAV `address`'s vehicle bus, as text (for run.json)."""
        k = self._k(address)
        return f"{self.channel}:{BASE_PORT + k}" if self.interface == "udp_multicast" else f"vcan{k}"

    def describe(self) -> dict[str, str]:
        coop = f"{self.channel}:{BASE_PORT}" if self.interface == "udp_multicast" else self.channel
        return {"vcan0": coop, **{f"veh{a}": self.vehicle_channel(a) for a in self.cavs}}

    def open_cooperation(self, raw: bool = False) -> can.BusABC:
        """A node's end: own frames dropped on udp_multicast (firmware_py.can.bus.OwnFrameFilter). `raw`:
        python-can's bus as it is, which on udp_multicast hands a sender its own frames back; for
        the tap, and for the world's vehicle link, which polls with recv(timeout=0): the filter
        returns None at the first own frame it drops, leaving the frames behind it queued."""
        if self.interface == "socketcan":
            return open_bus("socketcan", self.channel)
        return self._udp(BASE_PORT, raw, self.channel)

    def open_vehicle(self, address: int, raw: bool = False) -> can.BusABC:
        channel = self.vehicle_channel(address)
        if self.interface == "socketcan":
            try:
                return open_bus("socketcan", channel)
            except BusUnavailable as exc:
                raise BusUnavailable(f"CAV {address}'s vehicle bus {channel}: {exc} "
                                     f"(vcan_setup/setup_vcan.sh {channel})") from exc
        return self._udp(BASE_PORT + self._k(address), raw, channel)

    def _udp(self, port: int, raw: bool, name: str) -> can.BusABC:
        if port == BASE_PORT and not raw:
            return open_bus("udp_multicast", self.channel)  # its checks and messages, own frames dropped
        open_bus("udp_multicast", self.channel).shutdown()  # the same checks (group, route on lo) first
        try:
            inner = can.Bus(interface="udp_multicast", channel=self.channel, port=port, fd=True)
        except (OSError, can.CanError, ImportError) as exc:
            raise BusUnavailable(f"cannot open udp_multicast {name}: {exc}") from exc
        return inner if raw else OwnFrameFilter(inner)


def fileno(bus: can.BusABC) -> int:
    """The socket behind a tap, for select()."""
    return (bus.inner if isinstance(bus, OwnFrameFilter) else bus).fileno()
