"""Runs `uncap eval`'s jobs in worker processes and survives a worker that dies.

multiprocessing.Pool waits for ever for a task whose worker died (killed by the OOM killer, a
segfault in a native library): an eval once hung at 238 of 240 runs that way. ProcessPoolExecutor
notices the death (BrokenProcessPool) and fails every unfinished job with it; those are run again
in a fresh pool. Only a job that had started when its pool broke counts a death (each job leaves a
start marker), so the queued ones are not blamed; a job that dies more than `retries` times is
named in the error instead of hanging the evaluation.
"""

from __future__ import annotations

import multiprocessing
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any


class EvalWorkerDied(RuntimeError):
    """A job whose worker process died every time it ran; the message names the job."""


def _marked(fn: Callable[[Any], Any], marker: str, job: Any) -> Any:
    Path(marker).touch()
    return fn(job)


def run_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int, retries: int = 2,
             describe: Callable[[Any], str] = repr) -> Iterator[Any]:
    """Yield fn(job) for every job, in completion order, in `workers` spawned processes (one job each)."""
    pending = list(range(len(jobs)))
    deaths = [0] * len(jobs)
    ctx = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix="uncap-eval-") as markers:
        while pending:
            lost: list[int] = []
            with ProcessPoolExecutor(max(1, workers), mp_context=ctx, max_tasks_per_child=1) as pool:
                futures: dict[Future[Any], int] = {
                    pool.submit(_marked, fn, f"{markers}/{i}", jobs[i]): i for i in pending}
                waiting = set(futures)
                while waiting:
                    done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                    for future in done:
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            lost.append(futures[future])
                            continue
                        yield result
            for i in lost:
                marker = Path(f"{markers}/{i}")
                if marker.exists():  # it was running when the pool broke
                    deaths[i] += 1
                    marker.unlink()
            dead = [i for i in lost if deaths[i] > retries]
            if dead:
                raise EvalWorkerDied("; ".join(f"the worker running {describe(jobs[i])} died {deaths[i]} times"
                                               for i in dead))
            pending = sorted(lost)
