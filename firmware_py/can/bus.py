"""Open a python-can bus by interface name, with errors that say how to fix what is missing.

Interfaces: `socketcan` (vcan0 or can0; needs a kernel with CAN), `udp_multicast` (CAN FD between
processes; only inside a private network namespace, IPv4 group on lo, own frames dropped) and
`virtual` (one process only).
"""

from __future__ import annotations

import collections
import errno
import ipaddress
import subprocess
import time
from typing import Any

import can

INTERFACES = ("socketcan", "udp_multicast", "virtual")
DEFAULT_MULTICAST_GROUP = "239.74.163.2"  # python-can's IPv4 default; the IPv6 one fails on lo


class BusUnavailable(RuntimeError):
    """The requested bus cannot be opened here; the message names the fix."""


class OwnFrameFilter(can.BusABC):
    """Drops the frames a bus hands back to their own sender (udp_multicast loops them back)."""

    def __init__(self, inner: can.BusABC, remember: int = 4096) -> None:
        self.inner = inner
        self._pending: collections.Counter[tuple[int, bytes]] = collections.Counter()
        self._order: collections.deque[tuple[int, bytes]] = collections.deque()
        self._remember = remember
        self.own_frames_dropped = 0
        super().__init__(channel=getattr(inner, "channel_info", "filtered"))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        key = (msg.arbitration_id, bytes(msg.data))
        self._pending[key] += 1
        self._order.append(key)
        if len(self._order) > self._remember:  # a loopback that never came: forget it
            old = self._order.popleft()
            self._pending[old] -= 1
            if self._pending[old] <= 0:
                del self._pending[old]
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # An own frame is skipped, not reported as "nothing there": a polling reader (timeout 0)
        # must still get the peer frames queued behind it. The deadline bounds the whole call.
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self.inner.recv(remaining)
            if msg is None:
                return None, False
            if not self._is_own(msg):
                return msg, False

    def _is_own(self, msg: can.Message) -> bool:
        key = (msg.arbitration_id, bytes(msg.data))
        if self._pending.get(key, 0) <= 0:
            return False
        self._pending[key] -= 1
        if self._pending[key] == 0:
            del self._pending[key]
        try:
            self._order.remove(key)
        except ValueError:
            pass
        self.own_frames_dropped += 1
        return True

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def multicast_route_device(group: str) -> str | None:
    """The device the kernel would route `group` through, or None if it cannot say."""
    try:
        out = subprocess.run(["ip", "route", "get", group], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    words = out.stdout.split()
    return words[words.index("dev") + 1] if "dev" in words else None


def open_bus(interface: str, channel: str, *, fd: bool = True, **kwargs: Any) -> can.BusABC:
    if interface not in INTERFACES:
        raise BusUnavailable(f"unknown interface {interface!r}; choose one of {', '.join(INTERFACES)}")
    if interface == "socketcan":
        return _open_socketcan(channel, fd)
    if interface == "udp_multicast":
        return _open_multicast(channel or DEFAULT_MULTICAST_GROUP, fd)
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False, **kwargs)


def _open_socketcan(channel: str, fd: bool) -> can.BusABC:
    try:
        return can.Bus(interface="socketcan", channel=channel, fd=fd)
    except OSError as exc:  # python-can raises a plain OSError here, not a CanError
        if exc.errno == errno.EAFNOSUPPORT:
            raise BusUnavailable("this kernel has no SocketCAN (AF_CAN not supported): run the command "
                                 "inside vcan_setup/run-in-vm.sh, or use --interface udp_multicast "
                                 "inside vcan_setup/netns-run.sh") from exc
        if exc.errno == errno.ENODEV:
            raise BusUnavailable(f"no CAN interface {channel!r}: bring it up with vcan_setup/setup_vcan.sh") from exc
        raise BusUnavailable(f"cannot open socketcan {channel!r}: {exc}") from exc
    except can.CanError as exc:
        raise BusUnavailable(f"cannot open socketcan {channel!r}: {exc}") from exc


def _open_multicast(group: str, fd: bool) -> can.BusABC:
    try:
        address = ipaddress.ip_address(group)
    except ValueError:
        raise BusUnavailable(f"udp_multicast channel must be an IPv4 multicast group, got {group!r}") from None
    if address.version != 4 or not address.is_multicast:
        raise BusUnavailable(f"udp_multicast channel must be an IPv4 multicast group (the IPv6 group does "
                             f"not work on lo), got {group!r}")
    device = multicast_route_device(group)
    if device != "lo":
        # Multicast follows the default route, onto the network: refuse unless it stays on loopback.
        raise BusUnavailable(f"multicast group {group} would leave this host (route: {device or 'unknown'}); "
                             "run the command inside vcan_setup/netns-run.sh (a private network namespace "
                             "with 224.0.0.0/4 on lo)")
    try:
        inner = can.Bus(interface="udp_multicast", channel=group, fd=fd)
    except (OSError, can.CanError, ImportError) as exc:
        raise BusUnavailable(f"cannot open udp_multicast {group}: {exc} (needs python-can[multicast])") from exc
    return OwnFrameFilter(inner)
