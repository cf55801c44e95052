"""Typed rejections: what the codec returns instead of raising for bad bytes off the bus."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class RejectReason(enum.Enum):
    UNKNOWN_ID = "unknown_id"
    ILLEGAL_LENGTH = "illegal_length"  # not a CAN FD length (0-8, 12, 16, 20, 24, 32, 48, 64)
    LENGTH_MISMATCH = "length_mismatch"  # legal length, but not the one the DBC declares
    WRONG_FORMAT = "wrong_format"  # classic frame for an FD message, or 11/29-bit ID mismatch
    OUT_OF_RANGE = "out_of_range"  # a signal outside its declared values
    BAD_ADDRESS = "bad_address"  # source not a node address, or payload addresses != ID
    COUNTER_REPEAT = "counter_repeat"  # same rolling counter again: duplicate or replay
    COUNTER_JUMP = "counter_jump"  # counter moved by more than the tolerated gap
    AUTH_FAILED = "auth_failed"  # MAC did not verify (security layer)
    STALE_FRESHNESS = "stale_freshness"  # freshness outside the acceptance window (security layer)
    NOT_ALLOWED = "not_allowed"  # sender's role may not send this frame
    WRONG_BUS = "wrong_bus"  # a cooperation frame on the vehicle bus, or the reverse
    OWN_ADDRESS = "own_address"  # a frame claiming this node's own address as its source
    RX_OVERFLOW = "rx_overflow"  # past the node's per-cycle receive budget: drained and dropped unread


@dataclass(frozen=True, slots=True)
class Rejection:
    reason: RejectReason
    arbitration_id: int
    detail: str
    message_name: str | None = None

    def __str__(self) -> str:
        name = f" {self.message_name}" if self.message_name else ""
        return f"REJECTED {self.reason.value}{name} id=0x{self.arbitration_id:X}: {self.detail}"
