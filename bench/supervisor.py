"""The supervisor within and beyond its prior (issue 10): random plant mismatch and fault sets on
the first 18 s of Table 2, every controller, counted.

Within the prior (plant delay ≤ ``[supervisor] delay_max_s``; servo lag to 2 s, gain 0.5–1.5) no run
may have a negative true margin; a realistic rig (servo lag ≤ 20 ms, gain 0.9–1.1) should mostly
ride its faults out; beyond the prior (delay to 0.3 s) the braking distance is only as good as the lag the rig has
shown, so some may: each is counted and reported. Also: stops vs ride-outs and the lag learnt.

    python bench/supervisor.py [--runs 40] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.rehearsal import CONTROLLERS, make_controller, rehearse_controller
from gravcomp.pipeline.campaign import FAULT_NAMES, Fault, default_campaign_path, load_campaign
from gravcomp.pipeline.feasibility import check_campaign
from gravcomp.pipeline.reference import build_reference

STEPS = 1800
"""The first 18 s of Table 2 (the crossings at 15 s)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40, help="random cases per band (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    reference = build_reference(campaign).head(STEPS + 100)
    checks: dict = {}
    rng = np.random.default_rng(args.seed)
    prior = campaign.supervisor.delay_max_s
    bands = (("a realistic rig", (0.0, prior), 0.02, 0.1), ("within the prior", (0.0, prior), 2.0, 0.5),
             ("beyond the prior", (prior, 0.3), 2.0, 0.5))
    for band, (lo, hi), lag_max, gain_error in bands:
        rows = []
        for _ in range(args.runs):
            delay = float(rng.uniform(lo, hi))
            plant = dataclasses.replace(campaign.plant, delay_s=delay, servo_lag_s=float(rng.uniform(0, lag_max)),
                                        gain=tuple(rng.uniform(1 - gain_error, 1 + gain_error, 9)))
            mismatched = dataclasses.replace(campaign, plant=plant)
            faults = tuple(Fault(str(rng.choice(FAULT_NAMES)), s, s + float(rng.uniform(0.5, 3)),
                                 delay_s=max(delay, 0.02))
                           for s in rng.uniform(5, 12, int(rng.integers(0, 3))))
            jumped = jumped_reference(reference, faults)
            key = tuple((f.start_s, f.end_s) for f in faults if f.name == "reference-jump")
            if key not in checks:
                checks[key] = check_campaign(campaign, jumped)
            check = checks[key]
            for name in CONTROLLERS:
                start = time.perf_counter()
                res = rehearse_controller(name, make_controller(name, mismatched, jumped, check), mismatched,
                                          jumped, check, faults, steps=STEPS)
                rows.append((name, delay, res, time.perf_counter() - start))
        print(f"{band} (plant delay {lo:g}–{hi:g} s, servo lag 0–{lag_max:g} s, gain 1 ± {gain_error:g}, 0–2 faults), "
              f"{args.runs} cases × {len(CONTROLLERS)} controllers:")
        print("  controller  runs  stops  negative runs  negative samples  worst margin [mm]  lag learnt p50/max [s]")
        for name in CONTROLLERS:
            mine = [r for r in rows if r[0] == name]
            negative = [r for r in mine if r[2].metrics.negative_margin_samples > 0]
            samples = sum(r[2].metrics.negative_margin_samples for r in mine)
            worst = min(float(r[2].log.margins.min()) for r in mine)
            stops = sum(r[2].metrics.protective_stop is not None for r in mine)
            lags = [r[2].metrics.supervisor.lag_learnt_s or 0.0 for r in mine]
            print(f"  {name:10s}  {len(mine):4d}  {stops:5d}  {len(negative):13d}  {samples:16d}  "
                  f"{1e3 * worst:17.1f}  {np.median(lags):.3f}/{max(lags):.3f}")
            for _, delay, res, _ in negative:
                print(f"      negative: plant delay {delay:.3f} s, {res.metrics.negative_margin_samples} samples, "
                      f"worst {1e3 * res.log.margins.min():.1f} mm")


if __name__ == "__main__":
    main()
