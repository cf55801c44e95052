"""Model worker: results arrive later, bad ones are discarded, hung and crashed workers restart,
and the caller's side (submit, poll) never blocks. Small real time values keep this fast."""

from __future__ import annotations

import logging
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from firmware_py.model_worker import ModelWorker, WorkerSpec, WorkResult

# Measured here: a poll takes ~0.05 ms, one that restarts the worker (fork/exec) 1-9 ms. Real
# blocking would show as the hang timeout or forever; the margin absorbs OS preemption on a
# loaded 2-core machine.
POLL_LIMIT_S = 0.050
READY_TIMEOUT_S = 20.0


# Top-level so the spawned worker can import them by reference.
def load_model(scale: int) -> dict[str, int]:
    return {"scale": scale, "pid": os.getpid()}


def work(state: dict[str, int], payload: object) -> object:
    if payload == "hang":
        time.sleep(3600)
    if payload == "freeze":  # stops running Python at all: no heartbeat either
        os.kill(os.getpid(), signal.SIGSTOP)
    if payload == "crash":
        os._exit(7)
    if payload == "raise":
        raise ValueError("bad prompt")
    if isinstance(payload, tuple) and payload[0] == "delay":  # ("delay", x, seconds): a model that takes time
        time.sleep(payload[2])
        payload = payload[1]
    if isinstance(payload, tuple) and payload[0] == "slow":
        time.sleep(payload[1])
        return "slow done"
    assert isinstance(payload, int)
    return {"y": payload * state["scale"], "pid": state["pid"]}


def broken_init() -> None:
    raise FileNotFoundError("model.gguf")


class Poller:
    """Polls like the cycle would, timing every call."""

    def __init__(self, worker: ModelWorker) -> None:
        self.worker = worker
        self.durations_s: list[float] = []
        self.results: list[WorkResult] = []

    def poll(self, now: float | None = None, scene_version: int | None = None) -> list[WorkResult]:
        t = time.perf_counter()
        out = self.worker.poll(time.monotonic() if now is None else now, scene_version)
        self.durations_s.append(time.perf_counter() - t)
        self.results.extend(out)
        return out

    def until(self, cond: Callable[[], bool], timeout_s: float = 5.0, now: float | None = None) -> float:
        start = time.monotonic()
        while not cond():
            assert time.monotonic() - start < timeout_s, f"timed out; stats={self.worker.stats()}"
            self.poll(now)
            time.sleep(0.005)
        return time.monotonic() - start

    @property
    def worst_poll_s(self) -> float:
        return max(self.durations_s, default=0.0)


@pytest.fixture
def make_worker():
    workers: list[ModelWorker] = []

    def make(spec: WorkerSpec | None = None, ready: bool = True, **kw: object) -> ModelWorker:
        w = ModelWorker(spec or WorkerSpec(work, load_model, (3,)), **kw)  # type: ignore[arg-type]
        workers.append(w)
        w.start()
        if ready:
            assert w.wait_ready(READY_TIMEOUT_S)
        return w

    yield make
    for w in workers:
        w.close()


def submit_now(w: ModelWorker, payload: object, deadline_in_s: float = 10.0, scene: int = 0) -> int | None:
    now = time.monotonic()
    t = time.perf_counter()
    rid = w.submit(payload, now, now + deadline_in_s, scene)
    assert time.perf_counter() - t < POLL_LIMIT_S
    return rid


def test_results_arrive_in_a_later_poll_and_the_model_loads_once(make_worker) -> None:
    w = make_worker(WorkerSpec("test_model_worker:work", "test_model_worker:load_model", (3,)))
    p = Poller(w)
    # 0.5 s per request: a result in the poll right after submitting would mean submit waited for it
    ids = [submit_now(w, ("delay", x, 0.5)) for x in (1, 2, 3)]
    assert None not in ids
    assert p.poll() == []  # not in the same tick
    p.until(lambda: len(p.results) == 3)
    assert [r.request_id for r in p.results] == ids
    assert [r.value["y"] for r in p.results] == [3, 6, 9]
    assert len({r.value["pid"] for r in p.results}) == 1  # one process, init ran once
    assert all(r.error is None and r.received_at >= r.submitted_at for r in p.results)
    with pytest.raises(Exception, match="pickle"):  # cannot cross to the worker: fails here
        w.submit(lambda: 0, 0.0, 1.0)
    stats = w.stats()
    assert (stats["submitted"], stats["delivered"], stats["restarts"]) == (3, 3, 0)
    assert p.worst_poll_s < POLL_LIMIT_S


def test_hung_worker_is_killed_and_restarted_within_the_hang_timeout(make_worker) -> None:
    w = make_worker(hang_timeout_s=0.3)
    p = Poller(w)
    assert submit_now(w, "hang") is not None
    detected_after_s = p.until(lambda: w.stats()["hangs"] == 1)
    assert 0.3 <= detected_after_s < 0.3 + 0.2
    assert w.stats()["restarts"] == 1 and w.stats()["lost"] == 1
    assert submit_now(w, 1) is None  # restarting: the caller uses its fallback
    assert w.stats()["rejected_unavailable"] == 1
    p.until(lambda: w.ready, timeout_s=READY_TIMEOUT_S)
    submit_now(w, 2)
    p.until(lambda: len(p.results) == 1)
    assert p.results[0].value["y"] == 6
    assert p.worst_poll_s < POLL_LIMIT_S, sorted(p.durations_s)[-3:]


def test_hang_timeout_runs_on_the_injected_watchdog_clock(make_worker) -> None:
    watchdog_now = [0.0]
    w = make_worker(hang_timeout_s=5.0, heartbeat_timeout_s=60.0, watchdog_clock=lambda: watchdog_now[0])
    p = Poller(w)
    submit_now(w, "hang")
    for _ in range(5):
        p.poll()
    watchdog_now[0] = 4.9
    p.poll()
    assert w.stats()["hangs"] == 0
    watchdog_now[0] = 5.1
    p.poll()
    assert w.stats()["hangs"] == 1 and w.stats()["lost"] == 1


def test_frozen_worker_is_caught_by_the_heartbeat(make_worker) -> None:
    w = make_worker(hang_timeout_s=60.0, heartbeat_timeout_s=0.3)
    p = Poller(w)
    submit_now(w, "freeze")
    detected_after_s = p.until(lambda: w.stats()["hangs"] == 1)
    assert detected_after_s < 0.3 + 0.3
    assert p.worst_poll_s < POLL_LIMIT_S


def test_crashed_worker_is_restarted(make_worker) -> None:
    w = make_worker()
    p = Poller(w)
    old_pid = w.pid
    submit_now(w, "crash")
    p.until(lambda: w.stats()["crashes"] == 1)
    assert w.pid != old_pid
    assert w.stats()["restarts"] == 1 and w.stats()["lost"] == 1
    p.until(lambda: w.ready, timeout_s=READY_TIMEOUT_S)
    submit_now(w, 5)
    p.until(lambda: len(p.results) == 1)
    assert p.results[0].value["y"] == 15
    assert p.worst_poll_s < POLL_LIMIT_S


def test_late_and_stale_results_are_discarded_and_counted(make_worker) -> None:
    w = make_worker()
    p = Poller(w)
    # Caller time is data: a simulated caller clock, independent of the real one.
    assert w.submit(1, now=100.0, deadline=100.5) is not None
    p.until(lambda: w.stats()["late"] == 1, now=101.0)  # polled after the deadline
    assert w.submit(2, now=101.0, deadline=110.0, scene_version=1) is not None
    # The scene moves on (version 2) before the answer for version 1 comes back.
    p.poll(now=101.1, scene_version=2)
    p.until(lambda: w.stats()["stale"] == 1, now=101.2)
    assert p.results == []
    stats = w.stats()
    assert (stats["late"], stats["stale"], stats["delivered"], stats["dropped_unrun"]) == (1, 1, 0, 0)


def test_queued_requests_that_go_late_or_stale_never_run(make_worker) -> None:
    w = make_worker(max_pending=2)
    p = Poller(w)
    assert w.submit(("slow", 0.2), now=0.0, deadline=10.0, scene_version=1) is not None  # running
    assert w.submit(1, now=0.0, deadline=0.1, scene_version=1) is not None  # will be late
    assert w.submit(2, now=0.0, deadline=10.0, scene_version=1) is not None  # will be stale
    assert w.submit(3, now=0.0, deadline=10.0, scene_version=1) is None  # queue full
    assert w.stats()["rejected_full"] == 1
    assert w.submit(4, now=0.0, deadline=10.0, scene_version=2) is None  # still full; scene -> 2
    p.until(lambda: w.stats()["dropped_unrun"] == 2, now=1.0)
    stats = w.stats()
    assert (stats["late"], stats["stale"], stats["dispatched"]) == (1, 2, 1)  # slow one: stale too
    assert p.results == []


def test_work_error_reaches_the_caller(make_worker) -> None:
    w = make_worker()
    p = Poller(w)
    submit_now(w, "raise")
    p.until(lambda: len(p.results) == 1)
    assert p.results[0].value is None and p.results[0].error == "ValueError: bad prompt"
    assert w.stats()["errors"] == 1 and w.stats()["restarts"] == 0


def test_broken_init_restarts_with_backoff_and_rejects_meanwhile(
        make_worker, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="firmware_py.model_worker")
    w = make_worker(WorkerSpec(work, broken_init), ready=False, backoff_s=(0.05, 0.2))
    p = Poller(w)
    start = time.monotonic()
    while w.stats()["crashes"] < 4:
        assert time.monotonic() - start < 20.0, w.stats()
        p.poll()
        assert w.submit(1, time.monotonic(), time.monotonic() + 1.0) is None  # fallback meanwhile
        time.sleep(0.01)
    stats = w.stats()
    assert stats["ready"] is False and stats["restarts"] == stats["crashes"] == 4
    assert stats["rejected_unavailable"] == len(p.durations_s)
    delays = [float(m.group(1)) for r in caplog.records
              if (m := re.search(r"restarting in ([0-9.]+) s", r.getMessage()))]
    assert delays == [0.05, 0.1, 0.2, 0.2]  # doubling, capped: not a spawn per poll
    assert "FileNotFoundError: model.gguf" in caplog.text  # the child's traceback reaches the log
    assert p.worst_poll_s < POLL_LIMIT_S


def test_close_kills_a_hung_worker_promptly(make_worker) -> None:
    w = make_worker()
    submit_now(w, "hang")
    w.poll(time.monotonic())
    pid = w.pid
    t = time.monotonic()
    w.close()
    assert time.monotonic() - t < 1.0
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
    assert w.submit(1, 0.0, 1.0) is None


def test_interpreter_exit_cleans_up_the_worker(tmp_path: Path) -> None:
    script = tmp_path / "leave_it_running.py"
    script.write_text(textwrap.dedent("""
        import time, sys
        sys.path.insert(0, sys.argv[1])
        from firmware_py.model_worker import ModelWorker, WorkerSpec
        def hang(state, seconds):
            time.sleep(seconds)
        if __name__ == "__main__":
            w = ModelWorker(WorkerSpec(hang))
            w.start()
            assert w.wait_ready(20)
            w.submit(3600, time.monotonic(), time.monotonic() + 9e9)
            print(w.pid, flush=True)
            # no close(): the atexit hook must do it
    """))
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, str(script), str(root)], capture_output=True, text=True,
                         timeout=30, check=True)
    pid = int(out.stdout.strip())
    time.sleep(0.1)
    assert not Path(f"/proc/{pid}").exists()
