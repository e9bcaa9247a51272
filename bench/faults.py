"""Figures for faults on the default campaign: for each fault (a 2 s window from t = 20 s), the
worst margin, the samples with a negative margin (collisions), the recovery time, and whether the
rehearsal had to stop the rig. The MPC tracks the check's plan, as in ``gravcomp rehearse``.

    python bench/faults.py [--start 20] [--end 22]
"""

from __future__ import annotations

import argparse

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.pipeline.campaign import FAULT_NAMES, default_campaign_path, load_campaign, parse_fault
from gravcomp.pipeline.feasibility import check_campaign
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--start", type=float, default=20.0)
    parser.add_argument("--end", type=float, default=22.0)
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    base = build_reference(campaign)
    for name in FAULT_NAMES:
        fault = parse_fault(f"{name}@{args.start}:{args.end}")
        jumped = jumped_reference(base, (fault,))
        check = check_campaign(campaign, jumped)
        res = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, check), campaign, jumped, check,
                                  (fault,))
        f = res.metrics.faults[0]
        stop = res.metrics.protective_stop
        rec = "not within the run" if f.recovery_time_s is None else f"{f.recovery_time_s:.2f} s"
        print(f"{name:15s} worst margin {f.worst_margin_mm:8.1f} mm; negative-margin samples "
              f"{res.metrics.negative_margin_samples:5d}; error during {f.tracking_error_during_mm:8.3f} mm; "
              f"recovery {rec}; " + (f"protective stop at {stop.t_s:.2f} s" if stop else "ran to the end"))


if __name__ == "__main__":
    main()
