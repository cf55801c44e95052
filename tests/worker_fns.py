"""Work functions for the model-worker tests of the node (imported by the worker process)."""

from __future__ import annotations

import os
import time


def hang_forever(state, payload):
    while True:
        time.sleep(1.0)


def crash(state, payload):
    os._exit(3)


def die_once_then_square(job):
    """An eval job whose first worker dies (os._exit, as an OOM kill would end it); the retry succeeds."""
    marker, x = job
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(9)
    return x * x


def square_or_always_die(job):
    if job < 0:
        os._exit(9)
    return job * job
