"""Benchmark: the MPC controller step and the closed loop of Table 2, against a Clarabel baseline.

Runs, on the same reference, plant and initial state (one run each; medians are of the per-step
times):

1. ``fast+daqp`` — the shipped controller: tracking-priority, exact fast path, DAQP warm-started;
2. ``fast+clarabel`` — the same with Clarabel for the constrained steps (side by side with DAQP);
3. ``full+clarabel`` — the baseline: the full nine-input QP with the tracking equalities handed to
   Clarabel at every step (no fast path, no elimination);

and prints the step time p50/p99/max of each, the closed-loop wall times and the ratio of the
baseline's loop to the shipped one's. Then the whole rehearsal as ``gravcomp rehearse`` runs it
(reference, feasibility check, loop, every output file).
Targets (issue 4): step p50 ≤ 0.3 ms, p99 ≤ 1.5 ms; ratio ≥ 10×; the whole rehearsal ≤ 30 s.

    python bench/controller.py [--steps N]   (default: the whole campaign, 33,201 steps)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from gravcomp.cli import main as gravcomp
from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.rehearsal import rehearse_controller
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.feasibility import check_feasibility
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None)
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    reference = build_reference(campaign)
    check = check_feasibility(reference.t_s, reference.position, reference.velocity, campaign.rig)
    variants = {"fast+daqp": {"solver": "daqp"}, "fast+clarabel": {"solver": "clarabel"},
                "full+clarabel": {"solver": "clarabel", "eliminate": False}}
    walls = {}
    for name, kwargs in variants.items():
        ctl = MPCController(campaign, reference, **kwargs)
        t0 = time.perf_counter()
        res = rehearse_controller("mpc", ctl, campaign, reference, check, steps=args.steps)
        walls[name] = time.perf_counter() - t0
        st = res.log.step_ms
        worst = max(v.max for v in res.metrics.tracking_error_mm.values())
        print(f"{name:14s} {len(st)} steps: loop {walls[name]:7.2f} s; step p50 {np.percentile(st, 50):.3f} ms, "
              f"p99 {np.percentile(st, 99):.3f} ms, max {st.max():.3f} ms; QP steps {res.counts['qp']}, "
              f"fallbacks {res.counts['fallback']}; max tracking error {worst:.4f} mm")
    print(f"closed-loop ratio full+clarabel / fast+daqp: {walls['full+clarabel'] / walls['fast+daqp']:.1f}x "
          f"(target >= 10x); fast+clarabel / fast+daqp: {walls['fast+clarabel'] / walls['fast+daqp']:.1f}x")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        code = gravcomp(["rehearse", "-o", str(Path(tmp)), "--controllers", "mpc"])
        wall = time.perf_counter() - t0
    print(f"gravcomp rehearse (reference, check, loop, outputs): {wall:.1f} s, exit {code} (target <= 30 s)")


if __name__ == "__main__":
    main()
