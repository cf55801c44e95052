"""OwnFrameFilter: a bus that loops a sender's frames back (udp_multicast does) must hide them without
hiding the peer frames queued behind them. python-can's virtual bus with receive_own_messages=True
produces the same loopback on demand."""

from __future__ import annotations

import can

from firmware_py.can.bus import OwnFrameFilter


def _pair(channel: str) -> tuple[OwnFrameFilter, can.BusABC]:
    mine = OwnFrameFilter(can.Bus(interface="virtual", channel=channel, receive_own_messages=True))
    peer = can.Bus(interface="virtual", channel=channel)
    return mine, peer


def test_polling_reader_gets_the_peer_frame_behind_its_own_loopback():
    mine, peer = _pair("own-filter-poll")
    try:
        mine.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=True))
        peer.send(can.Message(arbitration_id=0x456, data=b"\x02", is_extended_id=True))
        got = mine.recv(0.0)
        assert got is not None and got.arbitration_id == 0x456
        assert mine.own_frames_dropped == 1
        assert mine.recv(0.0) is None
    finally:
        mine.shutdown()
        peer.shutdown()


def test_a_peer_frame_equal_to_an_own_one_is_still_delivered_once_the_loopback_is_consumed():
    mine, peer = _pair("own-filter-same")
    try:
        frame = can.Message(arbitration_id=0x321, data=b"\x07\x07", is_extended_id=True)
        mine.send(frame)
        peer.send(frame)
        got = mine.recv(0.0)
        assert got is not None and bytes(got.data) == b"\x07\x07"
        assert mine.recv(0.0) is None
    finally:
        mine.shutdown()
        peer.shutdown()
