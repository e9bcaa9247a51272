"""Benchmark: generating the Table 2 reference (keyframes to CSV-ready arrays).

Times the whole pipeline step that ``gravcomp reference`` runs before writing: load the campaign,
build the Pinocchio model, read the keyframes, time them (quintic), run FK and frame Jacobians for
every sample and assemble the CSV table. Prints the median over repeats, and samples per second.
Target (issue 2): ≤ 2 s for the whole campaign on this machine.

    python bench/reference.py [--repeats 7] [--retime keyframes|toppra]
"""

from __future__ import annotations

import argparse
import statistics
import time

from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--retime", choices=("keyframes", "toppra"), default="keyframes")
    args = parser.parse_args()
    times = []
    samples = 0
    for _ in range(args.repeats):
        start = time.perf_counter()
        campaign = load_campaign(default_campaign_path())
        reference = build_reference(campaign, args.retime)
        reference.table()
        times.append(time.perf_counter() - start)
        samples = reference.samples
    median = statistics.median(times)
    print(f"reference ({args.retime}) of Table 2: {samples} samples, median {median:.3f} s over "
          f"{args.repeats} runs (min {min(times):.3f} s, max {max(times):.3f} s), "
          f"{samples / median:,.0f} samples/s; target ≤ 2 s: {'met' if median <= 2.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
