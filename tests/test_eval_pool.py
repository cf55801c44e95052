"""uncap eval's process pool: a worker that dies loses no run and hangs nothing."""

from __future__ import annotations

import pytest

from hil_sim.sil.eval_pool import EvalWorkerDied, run_jobs
from worker_fns import die_once_then_square, square_or_always_die


def test_a_job_whose_worker_died_is_run_again_and_every_result_comes_back(tmp_path):
    jobs = [(str(tmp_path / f"m{i}"), i) for i in range(4)]
    (tmp_path / "m0").touch(), (tmp_path / "m2").touch()  # jobs 1 and 3 kill their first worker
    assert sorted(run_jobs(die_once_then_square, jobs, workers=2)) == [0, 1, 4, 9]


def test_a_job_that_always_kills_its_worker_is_named_instead_of_hanging():
    with pytest.raises(EvalWorkerDied, match="job -1"):
        list(run_jobs(square_or_always_die, [2, -1, 3], workers=2, describe=lambda j: f"job {j}"))
