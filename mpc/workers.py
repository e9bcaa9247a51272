"""Spawned worker processes, shared by a rehearsal's controllers and its outputs.

``Workers(jobs)`` starts its ``jobs`` processes at once and gives each a warm-up, importing what a
rehearsal's work needs (the controllers, the plant, the outputs, matplotlib: about 2–3 s a process
on a slow machine, where nothing is compiled to bytecode ahead), so that this overlaps whatever the
caller does next (``gravcomp rehearse``: its check). A process still importing leaves the second
warm-up to the other, though nothing guarantees it; a warm-up that fails is not reported (the work
that follows fails the same way, and says so). :meth:`Workers.run` then runs a list of
``(function, args)`` in them, the results in the list's order; the controllers and then the
outputs run in the same processes, started once.

The workers may run nicer than the caller (``gravcomp rehearse`` with one controller:
:data:`WORKER_NICENESS`), whose own work (the check, the loop) is then the critical path while they
warm up and write ``check/``. They ignore SIGINT: a Ctrl-C reaches the whole process group, and
the caller alone handles it (all or nothing, exit 130); leaving the context on an exception stops
the processes at once, the work in flight with them. Never inside a process that cannot have
children (a Dask worker is a daemon): the sweeps run each rehearsal in one process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future
from types import TracebackType
from typing import TypeVar

R = TypeVar("R")


WORKER_NICENESS = 5
"""How much nicer than its caller ``gravcomp rehearse`` runs its workers when it has one controller
[-] (``os.nice``): its own work is then on the critical path all along (the check while they warm
up, the loop while they write ``check/``) and has the cores first. With several controllers the
loops run in the workers, which run as nice as the caller: a nicer loop would lose more of its
periods to other processes on a shared machine, and its step times are reported."""


def _start_worker(niceness: int) -> None:
    """In a worker, first: SIGINT ignored (the caller handles a Ctrl-C for the whole group), and
    ``niceness`` added to its own (where the system lets it: it is a preference)."""
    import contextlib
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness and hasattr(os, "nice"):      # POSIX
        # a system that does not let a process lower its priority: as nice as its caller
        with contextlib.suppress(OSError):
            os.nice(niceness)


def _warm() -> None:
    """In a worker: import the modules a rehearsal's controllers and outputs run in."""
    from gravcomp.pipeline.files import load_figures

    load_figures()
    import gravcomp.mpc.comparison
    import gravcomp.mpc.outputs
    import gravcomp.mpc.rehearsal
    import gravcomp.pipeline.feasibility_report  # noqa: F401


class Workers:
    """``jobs`` (≥ 1) spawned processes, started and warmed on construction, ``niceness`` nicer than
    the caller (``os.nice``; 0: as nice); a context manager (leaving it waits for the work in flight
    and stops the processes; on an exception, at once)."""

    def __init__(self, jobs: int, niceness: int = 0) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.jobs = max(1, int(jobs))
        self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_start_worker, initargs=(int(niceness),))
        # one warm-up each: a process still importing leaves the next to the other
        self._warming = [self._pool.submit(_warm) for _ in range(self.jobs)]

    def submit(self, function: Callable[..., R], *args: object) -> Future[R]:
        """``function(*args)`` queued in the workers now, behind the work already queued; its result
        (or its exception) from the future returned."""
        return self._pool.submit(function, *args)

    def run(self, work: Sequence[tuple[Callable[..., R], tuple[object, ...]]],
            done: Callable[[int, int], None] | None = None) -> list[R]:
        """Each ``(function, args)`` of ``work`` run in the workers; the results in ``work``'s order.
        ``done(i, finished)`` is told as item i finishes, the ``finished``-th. An exception in one is
        raised here, the items not started cancelled (a staged output is then not committed)."""
        from concurrent.futures import as_completed

        futures: dict[Future[R], int] = {self._pool.submit(function, *args): i
                                         for i, (function, args) in enumerate(work)}
        results: dict[int, R] = {}
        try:
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                if done is not None:
                    done(futures[future], len(results))
        except BaseException:
            for future in futures:
                future.cancel()
            raise
        return [results[i] for i in range(len(work))]

    def close(self, cancel: bool = False) -> None:
        """Stop the processes after the work in flight; ``cancel``: now, the work in flight and the
        work not started dropped (the processes terminated: a controller's run is not waited for)."""
        if cancel:
            # ProcessPoolExecutor stops its processes only after their work (Python 3.14 adds
            # terminate_workers()); its table of processes is the only way to them before that
            for process in list(getattr(self._pool, "_processes", {}).values()):
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=cancel)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(cancel=exc_type is not None)
