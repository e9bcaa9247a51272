"""Each fault alone, with its default parameters and a 2 s window, at ``--starts`` start times
spread over the default campaign: collisions, protective stops, recovery times, for the MPC.

    python bench/fault_sweep.py [--starts 10] [--before 5] [--after 15] [--faults NAME,...]

Each case rehearses the campaign's window ``[t0 − before, t0 + 2 + after)`` s (the reference cut
there, its check and plan computed on the cut, the rig starting at rest on its first sample), the
fault from ``t0``; start times ``t0`` are spread evenly over the campaign, away from its ends. A
case with a protective stop prints its reason. Each fault's line counts the steps the MPC's stop
guard braked (:mod:`gravcomp.mpc.guard`): where it brakes, the command the controller wanted would
have left the supervisor no safe stop, and braking was the safe command that existed.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import check_any
from gravcomp.pipeline.campaign import (
    DEFAULT_FAULT_DURATION_S,
    FAULT_NAMES,
    Fault,
    default_campaign_path,
    load_campaign,
)
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--before", type=float, default=5.0)
    parser.add_argument("--after", type=float, default=15.0)
    parser.add_argument("--faults", default=",".join(FAULT_NAMES),
                        help="comma-separated faults to run (default: all seven)")
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    base = build_reference(campaign)
    end = float(base.t_s[-1])
    starts = np.linspace(args.before, end - DEFAULT_FAULT_DURATION_S - args.after, args.starts)
    print(f"{args.starts} start times from {starts[0]:.1f} to {starts[-1]:.1f} s; each case "
          f"{args.before:g} s before the fault, {DEFAULT_FAULT_DURATION_S:g} s of it, {args.after:g} s after")
    for name in args.faults.split(","):
        collisions = stops = braked = 0
        recoveries: list[float] = []
        worst = np.inf
        lines = []
        for t0 in starts:
            cut = window(base, t0 - args.before, t0 + DEFAULT_FAULT_DURATION_S + args.after)
            fault = Fault(name=name, start_s=args.before, end_s=args.before + DEFAULT_FAULT_DURATION_S)
            jumped = jumped_reference(cut, (fault,))
            check = check_any(campaign, jumped)
            res = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, check), campaign, jumped,
                                      check, (fault,))
            figures = res.metrics.faults[0]
            worst = min(worst, float(res.log.margins.min()) * 1e3)
            collisions += res.metrics.negative_margin_samples > 0
            braked += res.metrics.solver.guard_braked_steps
            if res.metrics.protective_stop is not None:
                stops += 1
                stop = res.metrics.protective_stop
                lines.append(f"    t0 {t0:7.1f} s: stopped {stop.t_s:.2f} s into its window (campaign time "
                             f"{t0 - args.before + stop.t_s:.2f} s): {stop.reason}")
            if figures.recovery_time_s is not None:
                recoveries.append(figures.recovery_time_s)
        rec = (f"recovery median {statistics.median(recoveries):.2f} s, max {max(recoveries):.2f} s "
               f"({len(recoveries)} of {len(starts)} recovered)" if recoveries else "no recovery within the runs")
        print(f"{name:15s} runs {len(starts)}; with a collision {collisions}; protective stops {stops}; worst margin "
              f"{worst:7.1f} mm; {rec}; steps the stop guard braked {braked}", flush=True)
        for line in lines:
            print(line)


if __name__ == "__main__":
    main()
