"""The shared worker processes (mpc/workers.py): results in the work's order, each item told as it
finishes, an exception raised where the work was asked for, and leaving on an exception stops the
processes at once instead of waiting for the work in flight; the workers run as nice as asked."""

from __future__ import annotations

import time

import pytest

from gravcomp.mpc.workers import Workers

LONG_S = 60.0
"""A task far longer than leaving on an exception may take [s]."""


def _after(seconds: float, value: int) -> int:
    time.sleep(seconds)
    return value


def _fail(message: str) -> None:
    raise ValueError(message)


def test_results_come_in_the_work_s_order_and_an_error_is_raised_here() -> None:
    told: list[tuple[int, int]] = []
    with Workers(2) as workers:
        # the first item is the slowest: the results still come in the work's order
        assert workers.run([(_after, (1.5, 1)), (_after, (0.0, 2)), (_after, (0.0, 3))],
                           lambda i, finished: told.append((i, finished))) == [1, 2, 3]
        assert sorted(i for i, _ in told) == [0, 1, 2] and [n for _, n in told] == [1, 2, 3]
        with pytest.raises(ValueError, match="no such thing"):
            workers.run([(_after, (0.0, 1)), (_fail, ("no such thing",))])
        assert workers.run([(_after, (0.0, 7))]) == [7]    # still usable after an error in one item


def test_leaving_on_an_exception_does_not_wait_for_the_work_in_flight() -> None:
    start = time.perf_counter()
    with pytest.raises(RuntimeError), Workers(2) as workers:
        workers.run([(_after, (0.0, 0))])            # both started (a warm-up each, then this)
        workers._pool.submit(_after, LONG_S, 1)
        time.sleep(0.5)
        raise RuntimeError("the caller failed")
    assert time.perf_counter() - start < LONG_S / 2


def _niceness() -> int:
    import os

    return os.nice(0)


def test_the_workers_run_as_nice_as_asked() -> None:
    """Workers started ``niceness`` nicer run that much nicer than the process that started them (at
    most the lowest priority there is), and as nice as it by default."""
    import os

    from gravcomp.mpc.workers import WORKER_NICENESS

    lowest_priority = 19
    own = os.nice(0)
    with Workers(2, WORKER_NICENESS) as workers:
        assert workers.run([(_niceness, ()), (_niceness, ())]) == [min(own + WORKER_NICENESS, lowest_priority)] * 2
    with Workers(1) as workers:
        assert workers.run([(_niceness, ())]) == [own]
