"""Jobs side by side in spawned processes: results in order, the first error raised after all jobs end."""

from functools import partial

import pytest

from dfnet.pipeline.parallel import run_side_by_side, side_by_side_possible


def test_results_come_back_in_job_order():
    assert run_side_by_side([partial(pow, 2, 10), partial(pow, 3, 2)]) == [1024, 9]


def test_more_jobs_than_workers_all_run_in_order():
    assert run_side_by_side([partial(pow, k, 2) for k in range(5)], workers=2) == [0, 1, 4, 9, 16]


def test_one_worker_runs_the_jobs_here_one_after_the_other():
    """In this process: a job need not be picklable (a lambda), and the order is the job order."""
    seen = []
    assert run_side_by_side([lambda: seen.append(1) or 1, lambda: seen.append(2) or 2], workers=1) == [1, 2]
    assert seen == [1, 2]


def test_an_error_in_one_job_is_raised():
    with pytest.raises(ValueError, match="invalid literal"):
        run_side_by_side([partial(int, "12"), partial(int, "not a number")])


def test_jobs_on_a_gpu_run_one_after_the_other():
    assert not side_by_side_possible("cuda")
