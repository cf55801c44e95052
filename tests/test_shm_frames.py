"""The shared-memory frame channel (firmware_py/perception/shm_frames.py): newest frame, sequence
numbers, a reader that starts late, and no torn frame under a writer in another process."""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np
import pytest

from firmware_py.perception.shm_frames import (
    ShmChannelError,
    ShmFrameReader,
    ShmFrameWriter,
    create_channel,
    unlink_channel,
)


@pytest.fixture
def channel():
    made = []

    def make(slot_bytes: int, slots: int = 3):
        shm = create_channel(f"uncap-test-{os.getpid()}-{len(made)}", slot_bytes, slots)
        made.append(shm)
        return shm.name.lstrip("/")
    yield make
    for shm in made:
        unlink_channel(shm)


def _frame(n: int, size: int) -> np.ndarray:
    """Every byte says which frame it belongs to, so a torn copy shows as mixed bytes."""
    out = np.full(size, n % 251, dtype=np.uint8)
    out[:8] = np.frombuffer(np.uint64(n).tobytes(), dtype=np.uint8)
    return out


def test_a_reader_that_starts_late_gets_the_newest_frame_and_counts_what_it_missed(channel):
    name = channel(64)
    writer = ShmFrameWriter(name)
    for n in range(1, 11):
        assert writer.write(_frame(n, 40), t_s=100.0 + n) == n
    reader = ShmFrameReader(name)
    frame = reader.read_new()
    assert frame is not None and frame.frame_no == 10 and frame.t_s == 110.0 and frame.data == _frame(10, 40).tobytes()
    assert reader.read_new() is None  # nothing new
    assert reader.latest().frame_no == 10  # but the newest is still there
    writer.write(b"abc", t_s=111.0)
    writer.write(b"defg", t_s=112.0)
    frame = reader.read_new()
    assert (frame.frame_no, frame.data) == (12, b"defg")
    assert reader.stats() == {"frames_read": 2, "skipped": 9 + 1, "retries": 0, "last_frame_no": 12}
    writer.close()
    reader.close()


def test_a_reader_before_the_first_frame_gets_none(channel):
    name = channel(16)
    reader = ShmFrameReader(name)
    assert reader.latest() is None and reader.read_new() is None
    reader.close()


def test_errors_name_the_channel_and_the_sizes(channel):
    with pytest.raises(ShmChannelError, match="uncap-test-nope"):
        ShmFrameReader("uncap-test-nope")
    name = channel(16)
    writer = ShmFrameWriter(name)
    with pytest.raises(ShmChannelError, match="17-byte frame does not fit a 16-byte slot"):
        writer.write(bytes(17), t_s=0.0)
    writer.close()
    with pytest.raises(ShmChannelError, match="slots >= 2"):
        create_channel("uncap-test-bad", 16, slots=1)


def test_a_slot_left_mid_write_is_never_returned(channel):
    # A writer killed between its two seq stores leaves the slot odd: a fault a live writer only
    # shows by chance, so the test leaves it there by hand (the slot header's first word).
    name = channel(16)
    writer = ShmFrameWriter(name)
    writer.write(b"complete", t_s=1.0)
    writer._meta[1][0] += np.uint64(1)  # frame 1 lives in slot 1 % 3; seq odd: being written
    reader = ShmFrameReader(name, max_retries=5)
    with pytest.raises(ShmChannelError, match="no consistent frame after 5 tries"):
        reader.latest()
    assert reader.retries == 5
    writer._meta[1][0] += np.uint64(1)
    assert reader.latest().data == b"complete"
    writer.close()
    reader.close()


def _write_frames(name: str, size: int, seconds: float) -> None:
    writer = ShmFrameWriter(name)
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        n += 1
        writer.write(_frame(n, size), t_s=float(n))
    writer.close()


def _attach_and_exit(name: str) -> None:
    ShmFrameReader(name).close()


def test_a_writer_in_another_process_never_hands_a_reader_a_torn_frame(channel):
    size = 1 << 20  # 1 MiB frames: a copy takes long enough for the writer to come round
    name = channel(size, slots=2)  # two slots: the writer is back in a slot as soon as possible
    ctx = multiprocessing.get_context("spawn")
    writer = ctx.Process(target=_write_frames, args=(name, size, 2.0))
    writer.start()
    reader = ShmFrameReader(name, max_retries=10_000)
    seen, last = 0, 0
    try:
        while writer.is_alive() or seen == 0:
            frame = reader.read_new()
            if frame is None:
                continue
            data = np.frombuffer(frame.data, dtype=np.uint8)
            n = int(np.frombuffer(frame.data[:8], dtype=np.uint64)[0])
            assert n == frame.frame_no and frame.t_s == float(n) and n > last
            assert np.all(data[8:] == n % 251), f"torn frame {n}"
            last, seen = n, seen + 1
    finally:
        writer.join(timeout=30)
        reader.close()
    assert writer.exitcode == 0 and seen > 10
    assert reader.skipped == last - seen  # every frame number accounted: read or skipped


def test_a_reader_process_exiting_leaves_the_segment_for_the_others(channel):
    name = channel(16)
    ShmFrameWriter(name).write(b"still here", t_s=0.0)
    proc = multiprocessing.get_context("spawn").Process(target=_attach_and_exit, args=(name,))
    proc.start()
    proc.join(timeout=60)
    assert proc.exitcode == 0
    time.sleep(0.2)
    reader = ShmFrameReader(name)  # raises if the reader's resource tracker had unlinked it
    assert reader.latest().data == b"still here"
    reader.close()
