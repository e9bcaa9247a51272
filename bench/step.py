"""The MPC step alone, as shipped (issue 16's measure): the thread CPU time of each
``MPCController.step`` call (plant, supervisor and loop excluded) along a closed-loop rehearsal of
the default campaign on its simulated rig, for horizons of 10, 40 and 80 steps (the MPC as
``gravcomp rehearse`` builds it: tracking the check's plan of the window).

    python bench/step.py [--horizons 10,40,80] [--seconds 60]   (--seconds 0: the whole campaign)

Prints, per horizon, the steps, the p50, p99 and max of the step's thread CPU time [µs], the share
of steps on the fast path and the QP, and the targets: p50 ≤ 30 µs and p99 ≤ 100 µs at N = 10,
p99 ≤ 1 ms at N = 40, p99 ≤ 5 ms at N = 80. Thread CPU, not wall: the machine is shared, and a
step preempted by another process is not slower. The first ``--seconds`` of the campaign (the
arm's first moves and the first close approach) unless told otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

TARGETS_US = {10: (30.0, 100.0), 40: (None, 1000.0), 80: (None, 5000.0)}
"""Issue 16's budgets per horizon: (p50, p99) of the step's thread CPU time [µs] (None: none set)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizons", default="10,40,80")
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()

    from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
    from gravcomp.mpc.sweep import window
    from gravcomp.mpc.workflow import check_any
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
    from gravcomp.pipeline.reference import build_reference

    base = load_campaign(default_campaign_path())
    reference = build_reference(base)
    if args.seconds > 0:
        reference = window(reference, 0.0, args.seconds)
    for horizon in (int(h) for h in args.horizons.split(",")):
        campaign = dataclasses.replace(base, controller=dataclasses.replace(base.controller, horizon_steps=horizon))
        check = check_any(campaign, reference)
        ctl = make_controller("mpc", campaign, reference, check)     # as shipped: tracking the check's plan
        spent: list[int] = []
        inner = ctl.step

        def timed(measurement, inner=inner, spent=spent):   # the step alone, in this thread's CPU time
            start = time.thread_time_ns()
            out = inner(measurement)
            spent.append(time.thread_time_ns() - start)
            return out

        ctl.step = timed    # type: ignore[method-assign]
        run = rehearse_controller("mpc", ctl, campaign, reference, check)
        us = np.array(spent) / 1e3
        p50, p99 = np.percentile(us, 50), np.percentile(us, 99)
        fast, qp = run.counts["fast"] / len(us), run.counts["qp"] / len(us)
        target_p50, target_p99 = TARGETS_US.get(horizon, (None, None))
        verdict = []
        if target_p50 is not None:
            verdict.append(f"p50 target {target_p50:.0f} µs {'met' if p50 <= target_p50 else 'NOT met'}")
        if target_p99 is not None:
            verdict.append(f"p99 target {target_p99:.0f} µs {'met' if p99 <= target_p99 else 'NOT met'}")
        stop = run.metrics.protective_stop
        print(f"N = {horizon:3d}: {len(us)} steps, thread CPU p50 {p50:7.1f} µs, p99 {p99:7.1f} µs, "
              f"max {us.max():8.1f} µs; fast {100 * fast:.0f} %, QP {100 * qp:.0f} %; "
              f"{'; '.join(verdict) or 'no target'}"
              + ("" if stop is None else f"; the rehearsal was STOPPED at {stop.t_s:.2f} s: {stop.reason}"))


if __name__ == "__main__":
    main()
