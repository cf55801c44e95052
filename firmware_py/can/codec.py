"""The one codec over cantools: typed messages in, CAN FD frames out, and back.

Encode validates once, at the boundary, and raises `EncodeError` naming the message and the cause.
Decode never raises for bytes off the bus: it returns a typed message or a `Rejection`
(unknown ID, illegal length, length mismatch, wrong format, out-of-range value, bad address,
counter repeat or jump). A rejected frame changes no state; only an accepted frame advances the
rolling-counter tracker.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Message as DbcMessage

from .counters import CounterTracker
from .ids import MESSAGE_KEY_MASK, is_node_address, pack_id, unpack_id
from .messages import (COOPERATION_TYPES, OBJECTS_PER_REPORT, TEXT_BYTES_PER_PACKET, VEHICLE_TYPES, CooperationMessage, Message,
                       ObjectReport, SpareRequest, VehicleMessage)
from .rejection import RejectReason, Rejection

DBC_DIR = Path(__file__).resolve().parents[2] / "dbc"
V2X_DBC = DBC_DIR / "v2x.dbc"
VEHICLE_DBC = DBC_DIR / "vehicle.dbc"
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
# Angles ride in fields wider than +-pi; anything beyond pi (plus half a step) is not an angle.
_ANGLE_SIGNALS = frozenset(("heading", "obj0_yaw", "obj1_yaw"))
_ANGLE_LIMIT = math.pi + 0.001


class EncodeError(ValueError):
    """A message that cannot go on the wire (a value out of its DBC range, a bad address)."""


class DbcError(ValueError):
    """A DBC file that is missing or does not match the typed messages."""


def load_dbc(path: Path) -> cantools.database.can.Database:
    path = Path(path)
    if not path.is_file():
        raise DbcError(f"DBC file not found: {path}")
    stat = path.stat()
    return _load_dbc_cached(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=16)
def _load_dbc_cached(path: str, _mtime_ns: int, _size: int) -> cantools.database.can.Database:
    # One parse per file version per process: a 64-CAV SIL builds hundreds of codecs, and the
    # database is only read after loading. The file's mtime and size make an edited file reload.
    try:
        db = cantools.database.load_file(path, strict=True)
    except Exception as exc:  # cantools raises many types for a bad file
        raise DbcError(f"cannot load DBC {path}: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise DbcError(f"{path} is not a CAN database")
    return db


class Codec:
    def __init__(self, v2x_dbc: Path = V2X_DBC, vehicle_dbc: Path = VEHICLE_DBC, *,
                 counters: CounterTracker | None = None) -> None:
        self.v2x_db = load_dbc(v2x_dbc)
        self.vehicle_db = load_dbc(vehicle_dbc)
        self.counters = counters
        self.decodes = 0  # frames given to decode (accepted or not)
        self._by_class: dict[type, DbcMessage] = {}
        self._v2x: dict[int, tuple[DbcMessage, type[CooperationMessage]]] = {}
        self._vehicle: dict[int, tuple[DbcMessage, type[VehicleMessage]]] = {}
        for cls in COOPERATION_TYPES:
            m = self._declared(self.v2x_db, cls.DBC_NAME, v2x_dbc, extended=True)
            self._v2x[m.frame_id & MESSAGE_KEY_MASK] = (m, cls)
            self._by_class[cls] = m
        for vcls in VEHICLE_TYPES:
            m = self._declared(self.vehicle_db, vcls.DBC_NAME, vehicle_dbc, extended=False)
            self._vehicle[m.frame_id] = (m, vcls)
            self._by_class[vcls] = m
        self._choices = {m.name: {s.name: frozenset(s.choices) for s in m.signals if s.choices}
                         for m in self._by_class.values()}

    @staticmethod
    def _declared(db: Any, name: str, path: Path, *, extended: bool) -> DbcMessage:
        try:
            m = db.get_message_by_name(name)
        except KeyError:
            raise DbcError(f"{path} does not declare message {name}") from None
        if not m.is_fd or m.length not in FD_LENGTHS or m.is_extended_frame != extended:
            raise DbcError(f"{path}: {name} must be a CAN FD message of a legal length "
                           f"({'29' if extended else '11'}-bit ID; set VFrameFormat)")
        return m

    # --- encode -------------------------------------------------------------------------------
    def dbc_message(self, cls: type) -> DbcMessage:
        return self._by_class[cls]

    def encode(self, msg: Message) -> can.Message:
        dbc = self._by_class.get(type(msg))
        if dbc is None:
            raise EncodeError(f"{type(msg).__name__} is not a message of the wire contract")
        try:
            signals = msg.to_signals()
            data = dbc.encode(signals, scaling=True, padding=False, strict=True)
            if isinstance(msg, CooperationMessage):
                arbitration_id = pack_id(dbc.frame_id, msg.destination, msg.source)
            else:
                arbitration_id = dbc.frame_id
        except (cantools.database.EncodeError, KeyError, ValueError, OverflowError, TypeError) as exc:
            raise EncodeError(f"cannot encode {dbc.name}: {exc}") from exc
        return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=dbc.is_extended_frame,
                           is_fd=True, bitrate_switch=True)

    # --- decode -------------------------------------------------------------------------------
    def v2x_message_keys(self) -> frozenset[int]:
        """The message keys (ID & MESSAGE_KEY_MASK) of the cooperation messages this codec decodes."""
        return frozenset(self._v2x)

    def vehicle_frame_ids(self) -> frozenset[int]:
        """The 11-bit IDs of the vehicle-bus messages this codec decodes."""
        return frozenset(self._vehicle)

    def lookup(self, arbitration_id: int, is_extended: bool) -> DbcMessage | None:
        """The declared message a frame ID belongs to, or None."""
        entry = (self._v2x.get(arbitration_id & MESSAGE_KEY_MASK) if is_extended
                 else self._vehicle.get(arbitration_id))
        return entry[0] if entry else None

    def decode_frame(self, frame: can.Message) -> Message | Rejection:
        return self.decode(frame.arbitration_id, bytes(frame.data), is_extended=frame.is_extended_id,
                           is_fd=frame.is_fd)

    def decode(self, arbitration_id: int, data: bytes, *, is_extended: bool, is_fd: bool = True) -> Message | Rejection:
        self.decodes += 1
        entry: tuple[DbcMessage, type] | None = (
            self._v2x.get(arbitration_id & MESSAGE_KEY_MASK) if is_extended else self._vehicle.get(arbitration_id))
        if len(data) not in FD_LENGTHS:
            return Rejection(RejectReason.ILLEGAL_LENGTH, arbitration_id, f"{len(data)} bytes is not a CAN FD length")
        if entry is None:
            return Rejection(RejectReason.UNKNOWN_ID, arbitration_id,
                             f"no message with this ID in the DBC ({'29' if is_extended else '11'}-bit)")
        dbc, cls = entry
        if not is_fd:
            return Rejection(RejectReason.WRONG_FORMAT, arbitration_id, "classic CAN frame for an FD message", dbc.name)
        if len(data) != dbc.length:
            return Rejection(RejectReason.LENGTH_MISMATCH, arbitration_id,
                             f"{len(data)} bytes, DBC declares {dbc.length}", dbc.name)
        try:
            sig = dbc.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # cantools raises several types; none may escape
            return Rejection(RejectReason.OUT_OF_RANGE, arbitration_id, f"undecodable: {exc}", dbc.name)
        problem = self._range_problem(dbc.name, sig)
        if problem:
            return Rejection(RejectReason.OUT_OF_RANGE, arbitration_id, problem, dbc.name)
        if issubclass(cls, CooperationMessage):
            _, address = unpack_id(arbitration_id)
            if not is_node_address(address.source):
                return Rejection(RejectReason.BAD_ADDRESS, arbitration_id,
                                 f"source address 0x{address.source:02X} is reserved", dbc.name)
            msg: Message = cls.from_signals(sig, address.source, address.destination)
            if isinstance(msg, SpareRequest):
                bad = msg.address_problem(sig)
                if bad:
                    return Rejection(RejectReason.BAD_ADDRESS, arbitration_id, bad, dbc.name)
            stream = (address.source, dbc.name)
        else:
            msg = cls.from_signals(sig)
            stream = (-1, dbc.name)
        if self.counters is not None:
            reason = self.counters.check(stream, msg.counter)
            if reason is not None:
                if reason is RejectReason.COUNTER_JUMP:
                    self.counters.note_jump(stream, msg.counter)
                return Rejection(reason, arbitration_id, f"counter {msg.counter}", dbc.name)
            self.counters.commit(stream, msg.counter)
        return msg

    def _range_problem(self, name: str, sig: dict[str, Any]) -> str | None:
        for signal, allowed in self._choices[name].items():
            if int(sig[signal]) not in allowed:
                return f"{signal}={sig[signal]} is not a declared value"
        for signal in _ANGLE_SIGNALS.intersection(sig):
            if abs(sig[signal]) > _ANGLE_LIMIT:
                return f"{signal}={sig[signal]:.4f} rad is outside [-pi, pi]"
        if name == ObjectReport.DBC_NAME and sig["n_objects"] > OBJECTS_PER_REPORT:
            return f"n_objects={sig['n_objects']} > {OBJECTS_PER_REPORT}"
        if name == "TEXT_DATA" and sig["n_bytes"] > TEXT_BYTES_PER_PACKET:
            return f"n_bytes={sig['n_bytes']} > {TEXT_BYTES_PER_PACKET}"
        return None
