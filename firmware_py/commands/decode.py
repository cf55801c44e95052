"""`uncap decode LOG [--dbc PATH ...]`: one readable line per frame, and a count of rejections."""

from __future__ import annotations

import argparse
import dataclasses
import enum
import sys
from pathlib import Path
from typing import Any

from firmware_py.can.candump_log import LogStats, read_candump
from firmware_py.can.codec import V2X_DBC, VEHICLE_DBC, Codec, DbcError
from firmware_py.can.counters import CounterTracker
from firmware_py.can.rejection import Rejection


def register(sub: Any) -> None:
    p = sub.add_parser("decode", help="decode a candump -L log with the project's DBC files")
    p.add_argument("log", type=Path)
    p.add_argument("--dbc", type=Path, action="append",
                   help="v2x DBC, then optionally the vehicle DBC (default: dbc/v2x.dbc dbc/vehicle.dbc)")
    p.add_argument("--no-counter-check", action="store_true", help="do not check rolling counters")
    p.set_defaults(func=run)


def _value(v: Any) -> str:
    if isinstance(v, enum.Enum):
        return v.name.lower()
    if isinstance(v, float):
        return f"{v:.4f}".rstrip("0").rstrip(".")
    if isinstance(v, tuple):
        return "(" + ",".join(_value(x) for x in v) + ")"
    if dataclasses.is_dataclass(v):
        return "{" + " ".join(f"{f.name}={_value(getattr(v, f.name))}" for f in dataclasses.fields(v)) + "}"
    return str(v)


def describe(msg: Any) -> str:
    head, rest = [], []
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        if f.name in ("source", "destination"):
            head.append(f"{'src' if f.name == 'source' else 'dst'}=0x{value:02X}")
        else:
            rest.append(f"{f.name}={_value(value)}")
    return " ".join([msg.DBC_NAME, *head, *rest])


def run(args: argparse.Namespace) -> int:
    dbcs = args.dbc or [V2X_DBC, VEHICLE_DBC]
    try:
        codec = Codec(dbcs[0], dbcs[1] if len(dbcs) > 1 else VEHICLE_DBC)
    except DbcError as exc:
        print(f"uncap decode: {exc}", file=sys.stderr)
        return 2
    # a rolling-counter tracker per bus: each vehicle bus (veh1, veh2, ...) carries its own
    # EGO_STATE stream under the same ID, which one tracker would see as repeats
    trackers: dict[str, CounterTracker] = {}
    stats = LogStats()
    decoded = rejected = 0
    out = sys.stdout
    try:
        for frame in read_candump(args.log, stats):
            if not args.no_counter_check:
                codec.counters = trackers.setdefault(str(frame.channel), CounterTracker())
            result = codec.decode_frame(frame)
            if isinstance(result, Rejection):
                rejected += 1
                out.write(f"({frame.timestamp:.6f}) {frame.channel} {result}\n")
            else:
                decoded += 1
                out.write(f"({frame.timestamp:.6f}) {frame.channel} {describe(result)}\n")
    except OSError as exc:
        print(f"uncap decode: cannot read {args.log}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if stats.dropcount_lines or stats.malformed_lines:
        out.write(f"skipped lines: {stats.dropcount_lines + stats.malformed_lines} "
                  f"(DROPCOUNT: {stats.dropcount_lines}, malformed: {stats.malformed_lines})\n")
    out.write(f"frames: {stats.frames} decoded: {decoded} rejected: {rejected}\n")
    return 0

