"""One sweep run as a worker runs it: the whole default campaign, the MPC, the nominal box's first
sample (a rig with gain errors, servo lag and noise, an arm that runs late and is measured with
noise and latency), in this process; its wall time and where the loop's time goes.

    python bench/run.py [--repeat 3] [--window START_S:END_S]

Prints the median wall time of ``rehearse_task`` over ``--repeat`` runs (the first call in the
process also loads the compiled kernels: it is run once before the timing), the per-step time,
and a line per hot function: its calls, the mean time per call [µs] and its share of the loop
(each function wrapped by a timer: the wrappers add about 0.3 µs a call, and nested functions are
counted in their callers too). The worst margin and the tracking error are printed to show the run
is the same whatever the speed.
"""

from __future__ import annotations

import argparse
import collections
import functools
import statistics
import time
from collections.abc import Callable
from typing import Any


def _timed(owner: Any, name: str, label: str, spent: dict[str, float], calls: collections.Counter[str]) -> None:
    inner: Callable[..., Any] = getattr(owner, name)

    @functools.wraps(inner)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[label] += time.perf_counter() - start
            calls[label] += 1

    setattr(owner, name, wrapper)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--window", default=None, metavar="START_S:END_S")
    args = parser.parse_args()

    from gravcomp.mpc import arm, controller, estimator, guard, plant, safety, supervisor
    from gravcomp.mpc.sweep import Shared, SweepSpec, rehearse_task, tasks_of, window
    from gravcomp.mpc.sweep_space import default_vary
    from gravcomp.mpc.workflow import check_any
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
    from gravcomp.pipeline.reference import build_reference

    campaign = load_campaign(default_campaign_path())
    spec = SweepSpec(runs=1, seed=1, vary=default_vary(), window_s=None, controllers=("mpc",),
                     campaign_sha256=campaign.sha256)
    reference = build_reference(campaign)
    if args.window is not None:
        start_s, end_s = (float(v) for v in args.window.split(":"))
        reference = window(reference, start_s, end_s)
    shared = Shared(campaign, reference, check_any(campaign, reference), tuple(v[0] for v in spec.vary),
                    spec.controllers)
    task = next(iter(tasks_of(spec)))
    rehearse_task(task, shared)            # loads the compiled kernels
    walls, loops = [], []
    for _ in range(args.repeat):
        start = time.perf_counter()
        row = rehearse_task(task, shared)[0]
        walls.append(time.perf_counter() - start)
        loops.append(float(row["wall_time_s"]))
    steps = reference.samples
    print(f"{steps} steps; run {statistics.median(walls):.2f} s, loop {statistics.median(loops):.2f} s "
          f"(median of {args.repeat}), {1e6 * statistics.median(loops) / steps:.0f} µs a step; worst margin "
          f"{row['worst_margin_mm']:.4f} mm, tracking max {row['tracking_max_mm']:.6f} mm")

    spent: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter[str] = collections.Counter()
    for owner, name in [(controller.MPCController, "step"), (controller.MPCController, "formulate"),
                        (controller.MPCController, "plan_of"), (estimator.ResponseEstimate, "observe"),
                        (estimator.Estimator, "observe"), (arm.ArmTracker, "update"), (arm.SimulatedArm, "measure"),
                        (supervisor.Supervisor, "check"), (plant.Plant, "step"), (safety.SafetyLayer, "correct"),
                        (guard.StopGuard, "guard")]:
        _timed(owner, name, f"{owner.__name__}.{name}", spent, calls)
    start = time.perf_counter()
    loop = float(rehearse_task(task, shared)[0]["wall_time_s"])
    print(f"timed once more with the wrappers: run {time.perf_counter() - start:.2f} s, loop {loop:.2f} s")
    for label, total in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {label:32s} {calls[label]:7d} calls {1e6 * total / calls[label]:7.1f} µs "
              f"{100 * total / loop:5.1f} % of the loop")


if __name__ == "__main__":
    main()
