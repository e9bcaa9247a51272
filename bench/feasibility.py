"""Benchmark: the full feasibility check of the default campaign, and a placement search.

1. ``check``: reference (33,201 samples) + closed form + offset-schedule QP (Clarabel) + report
   files (markdown, JSON, four PNGs), median over repeats; the compute part alone is printed too.
   Target (issue 3): ≤ 5 s.
2. ``place``: 360 yaw angles × a 5 × 5 grid of x, z (9,000 mount poses). Target: ≤ 60 s.

    python bench/feasibility.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.feasibility import check_feasibility
from gravcomp.pipeline.feasibility_report import write_report
from gravcomp.pipeline.placement import search_placement
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    total, compute, schedule = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            start = time.perf_counter()
            campaign = load_campaign(default_campaign_path())
            ref = build_reference(campaign)
            result = check_feasibility(ref.t_s, ref.position, ref.velocity, campaign.rig)
            compute.append(time.perf_counter() - start)
            write_report(result, campaign, Path(tmp))
            total.append(time.perf_counter() - start)
            schedule.append(result.schedule.wall_time_s)
    s = result.schedule
    print(f"check of Table 2 ({len(ref.t_s)} samples): median {statistics.median(total):.2f} s with report files "
          f"(compute {statistics.median(compute):.2f} s, of which schedule QP {statistics.median(schedule):.2f} s: "
          f"{s.variables} variables, {s.rows} rows, {s.rounds} rounds, {s.iterations} Clarabel iterations) over "
          f"{args.repeats} runs; target ≤ 5 s: {'met' if statistics.median(total) <= 5 else 'NOT met'}")
    start = time.perf_counter()
    search = search_placement(campaign, yaw_steps=360, grid=5, span_m=1.0)
    wall = time.perf_counter() - start
    print(f"placement search: {len(search.candidates)} mount poses (360 yaws x 5 x 5) in {wall:.2f} s; "
          f"target ≤ 60 s: {'met' if wall <= 60 else 'NOT met'}")


if __name__ == "__main__":
    main()
