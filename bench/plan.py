"""Benchmark: the optimal-avoidance plan on the default campaign, against its bounds, and the MPC
that tracks it against the baselines.

1. The plan alone (median over repeats) and ``check`` with it (reference + plan + report files):
   targets ≤ 5 s and ≤ 6 s (issue 9). Its worst margin against m* (the best achievable), its share
   of samples ≥ 95 % of min(m*, target), its balance max/std against the LP bound.
2. The rehearsal of mpc, pid, reactive and spread: worst margin, margin efficiency, balance max/std
   against the bound, tracking, protective stops, step p50/p99.

    python bench/plan.py [--repeats 3] [--no-rehearsal]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from gravcomp.cli import main as gravcomp
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.collision import boundaries
from gravcomp.pipeline.plan import plan_offsets
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-rehearsal", action="store_true")
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    ref = build_reference(campaign)
    xc = ref.position[:, :, 0]
    b = boundaries(ref.position[:, :, 2], ref.velocity[:, :, 2], campaign.rig)
    walls, plans = [], []
    for _ in range(args.repeats):
        start = time.perf_counter()
        plans.append(plan_offsets(ref.t_s, xc, np.column_stack([b.f31, b.f53]), campaign.rig, campaign.plan,
                                  campaign.controller.clearance_m))
        walls.append(time.perf_counter() - start)
    p = plans[-1]
    print(f"plan: median {statistics.median(walls):.2f} s with the bound LP (QP {p.wall_time_s:.2f} s, "
          f"{p.variables} offsets, {p.rows} rows, {p.rounds} round(s), {p.iterations} iterations; bound LP "
          f"{p.bound_time_s:.2f} s); target 5 s")
    print(f"  worst margin {1e3 * p.min_margin_m:.1f} mm, best achievable m* {1e3 * p.best_m.min():.1f} mm "
          f"({1e3 * (p.best_m.min() - p.min_margin_m):.1f} mm below, backoff {1e3 * campaign.plan.backoff_m:.0f} mm); "
          f">= 95 % of min(m*, target) in {100 * p.margin_share_95:.2f} % of samples")
    print(f"  balance max |s10| {1e3 * abs(p.s10).max():.0f} mm (std {1e3 * p.s10.std():.1f}), max |s11| "
          f"{1e3 * abs(p.s11).max():.0f} mm (std {1e3 * p.s11.std():.1f}); bound (LP, winch limits) "
          f"{1e3 * p.balance_bound_m:.1f} mm: the plan's max is {1e3 * (p.balance_max_m - p.balance_bound_m):.0f} mm "
          f"above it (it minimises the mean square, not the max)")
    with tempfile.TemporaryDirectory() as tmp:
        checks = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            code = gravcomp(["check", "-o", str(Path(tmp) / "check")])
            checks.append(time.perf_counter() - start)
        print(f"check with the plan and its report files: median {statistics.median(checks):.2f} s (exit {code}); "
              f"target 6 s")
        if args.no_rehearsal:
            return
        import json

        out = Path(tmp) / "rehearse"
        start = time.perf_counter()
        code = gravcomp(["rehearse", "-o", str(out)])
        wall = time.perf_counter() - start
        data = json.loads((out / "comparison.json").read_text())
        print(f"rehearse (mpc, pid, reactive, spread): {wall:.1f} s, exit {code}")
        print("  controller  worst margin [mm]  efficiency min/p5/share95  s10 max/std  s11 max/std [mm]  "
              "tracking max [mm]  stop  step p50/p99 [ms]")
        for name, m in data.items():
            eff, bal = m["margin_efficiency"], m["balance_mm"]
            track = max(v["max"] for v in m["tracking_error_mm"].values())
            print(f"  {name:10s} {min(m['min_margin_mm'].values()):17.1f}  {eff['min']:.3f}/{eff['p5']:.3f}/"
                  f"{eff['share_95']:.4f}  {bal['s10']['max']:6.0f}/{bal['s10']['std']:5.1f}  "
                  f"{bal['s11']['max']:6.0f}/{bal['s11']['std']:5.1f}  {track:16.4f}  "
                  f"{'yes' if m['protective_stop'] else 'no':4s}  {m['step_time_ms']['p50']:.3f}/"
                  f"{m['step_time_ms']['p99']:.3f}")
        print(f"  balance bound {next(iter(data.values()))['balance_bound_mm']:.1f} mm")


if __name__ == "__main__":
    main()
