"""Frames the kernel dropped at a full UDP receive buffer, per process and bus port (Linux /proc).

On udp_multicast nothing arbitrates: a flood is lost where a receiver's socket buffer overflows,
and the kernel counts it per socket (/proc/net/udp, last column `drops`). The parent reads these
for its own children's sockets (by the socket inodes in /proc/PID/fd) while they are still alive,
at the end of the run. Not for socketcan (a vcan has no receive buffer drops of this kind here).
"""

from __future__ import annotations

import os
from pathlib import Path


def _inodes(pid: int) -> set[str]:
    out = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                out.add(link[8:-1])
    except OSError:
        pass
    return out


def socket_drops(pids: dict[str, int | None], inherited: int | None = None) -> dict[str, dict[str, int]]:
    """name -> {port: drops} for each process's UDP sockets (ports as text). `inherited`: a PID
    (the parent) whose sockets the others hold too, from the fork: counted for it alone."""
    parent = _inodes(inherited) if inherited is not None else set()
    rows: dict[str, tuple[str, int]] = {}  # inode -> (port, drops)
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) >= 13:
                rows[f[9]] = (str(int(f[1].rsplit(":", 1)[1], 16)), int(f[12]))
    out: dict[str, dict[str, int]] = {}
    for name, pid in pids.items():
        if pid is None:
            continue
        mine: dict[str, int] = {}
        for inode in _inodes(pid) - (parent if pid != inherited else set()):
            if inode in rows:
                port, drops = rows[inode]
                mine[port] = mine.get(port, 0) + drops
        if mine:
            out[name] = mine
    return out
