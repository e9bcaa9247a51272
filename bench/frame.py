"""The closed loop's frame, part by part: where each period of a default-campaign rehearsal goes
for each controller (issue 16: the loop, not only the step).

    python bench/frame.py [--controllers mpc,pid,reactive,spread] [--seconds 0]   (0: the whole campaign)

Runs each controller's loop as ``gravcomp rehearse`` runs it (the check's plan, the simulated rig,
the supervisor) with the plant's step and interlock reading, the supervisor's check, the
controller's step and the log's write each timed in wall time (``perf_counter_ns``, about 0.1 µs a
timer), and prints per controller the loop's wall time and µs per period, and each part's p50 and
mean [µs] and total [s]; "the rest" is the loop's own Python between them. Wall, not thread CPU:
the loop is the whole process's work here, so run it on a quiet machine and compare runs of the
same session.
"""

from __future__ import annotations

import argparse
import collections
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np


def _timed(owner: Any, name: str, into: list[int]) -> None:
    """Replace ``owner.name`` by the same call that appends its wall time [ns] to ``into``."""
    inner: Callable[..., Any] = getattr(owner, name)
    clock = time.perf_counter_ns

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        out = inner(*args, **kwargs)
        into.append(clock() - start)
        return out

    setattr(owner, name, timed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="mpc,pid,reactive,spread")
    parser.add_argument("--seconds", type=float, default=0.0)
    args = parser.parse_args()

    from gravcomp.mpc import plant, rehearsal, supervisor
    from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
    from gravcomp.mpc.sweep import window
    from gravcomp.mpc.workflow import check_any
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
    from gravcomp.pipeline.reference import build_reference

    campaign = load_campaign(default_campaign_path())
    reference = build_reference(campaign)
    if args.seconds > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # the arm still moving at the window's end
            reference = window(reference, 0.0, args.seconds)
    check = check_any(campaign, reference)
    spent: dict[str, list[int]] = collections.defaultdict(list)
    _timed(plant.Plant, "step", spent["plant step and reading"])
    _timed(plant.Plant, "interlock", spent["interlock reading"])
    _timed(supervisor.Supervisor, "check", spent["supervisor check"])
    _timed(rehearsal._StepBuffers, "put", spent["log write"])
    for name in args.controllers.split(","):
        for times in spent.values():
            times.clear()
        controller = make_controller(name, campaign, reference, check)
        steps: list[int] = []
        _timed(controller, "step", steps)
        start = time.perf_counter()
        run = rehearse_controller(name, controller, campaign, reference, check)
        wall = time.perf_counter() - start
        periods = len(steps)
        print(f"{name}: {periods} periods in {wall:.2f} s, {1e6 * wall / periods:.1f} µs a period "
              f"(min margin {run.metrics.worst_margin_mm:.1f} mm)")
        parts = {"controller step": steps, **spent}
        accounted = 0.0
        for part, times in parts.items():
            us = np.asarray(times) / 1e3
            accounted += us.sum() / 1e6
            print(f"  {part:24s} p50 {np.median(us):6.1f} µs  mean {us.mean():6.1f} µs  total {us.sum() / 1e6:5.2f} s")
        print(f"  {'the rest (the loop)':24s} {'':27s} total {wall - accounted:5.2f} s")


if __name__ == "__main__":
    main()
