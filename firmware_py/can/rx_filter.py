"""Receive acceptance filter: which frame IDs a node takes off each bus, decided from the ID alone.

Built once from the codec's DBC tables (dbc/v2x.dbc, dbc/vehicle.dbc), as a CAN controller's
acceptance filters are set up once: the node applies it before the SecOC verifier and the codec, so
a frame it cannot or need not decode costs it a set lookup, not a CMAC and a cantools decode.

On the cooperation bus (29-bit IDs: message type, destination, source; firmware_py/can/ids.py) a
frame is refused when
  * its ID is 11-bit (`wrong_bus`),
  * its source is the node's own address (`own_address`: somebody else using it),
  * its message key (ID & 0x1FFF0000) is not a cooperation message of the DBC (`unknown_id`; a
    babbler's ID 0x0);
and it is passed over, not refused, when its destination is another node (`not_for_us`: a request
or an answer between two others; nothing of it is verified or decoded).
On the vehicle bus (11-bit IDs) a frame is refused when its ID is 29-bit (`wrong_bus`), is one the
node itself sends (`not_allowed`: VEHICLE_COMMAND), or is not in the DBC (`unknown_id`).
Everything else (lengths, format, MAC, freshness, values, counters) is for the verifier and codec.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable

from .codec import Codec
from .ids import BROADCAST, MESSAGE_KEY_MASK
from .rejection import RejectReason


class Verdict(enum.Enum):
    ACCEPT = "accept"  # on to the verifier and the codec
    NOT_FOR_US = "not_for_us"  # addressed to another node: passed over, no error


class AcceptanceFilter:
    def __init__(self, codec: Codec, address: int, *, own_vehicle_ids: Iterable[int] = ()) -> None:
        self.address = address
        self.v2x_keys = codec.v2x_message_keys()
        self.own_vehicle_ids = frozenset(own_vehicle_ids)
        self.vehicle_ids = codec.vehicle_frame_ids() - self.own_vehicle_ids
        self._for_us = frozenset((address, BROADCAST))

    def v2x(self, arbitration_id: int, is_extended: bool) -> RejectReason | Verdict:
        if not is_extended:
            return RejectReason.WRONG_BUS
        if arbitration_id & 0xFF == self.address:
            return RejectReason.OWN_ADDRESS
        if arbitration_id & MESSAGE_KEY_MASK not in self.v2x_keys:
            return RejectReason.UNKNOWN_ID
        if (arbitration_id >> 8) & 0xFF not in self._for_us:
            return Verdict.NOT_FOR_US
        return Verdict.ACCEPT

    def vehicle(self, arbitration_id: int, is_extended: bool) -> RejectReason | Verdict:
        if is_extended:
            return RejectReason.WRONG_BUS
        if arbitration_id in self.own_vehicle_ids:
            return RejectReason.NOT_ALLOWED  # the node's own output, echoed or forged
        if arbitration_id not in self.vehicle_ids:
            return RejectReason.UNKNOWN_ID
        return Verdict.ACCEPT
