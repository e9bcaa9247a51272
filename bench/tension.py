"""The tension plan over the whole default campaign: its time, and what it achieves against what
no cables achieve.

    python bench/tension.py [--repeats 5] [--campaign examples/five_point/campaign.toml]

Prints the median wall time of the static loads (batched kinematics of every sample) and of the
bounded least squares (issue budget: both together ≤ 2 s), the tensions' range per unit, the peak
tension rate against its limit, the share of the arm's weight the cables carry, and the largest
residual joint moment with the cables against the largest without (issue: ≤ 5 %), and how far the
tie-broken plan is from the bound, the plan by the moments alone (the root of the weighted squared
moments per sample [N·m]; the tie-break's only purpose is to make the plan unique, module docstring
of ``pipeline/tension.py``).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.reference import build_reference, campaign_model
from gravcomp.pipeline.statics import static_loads
from gravcomp.pipeline.tension import plan_tensions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--campaign", default=None, help="a campaign.toml (default: the packaged Table 2 one)")
    args = parser.parse_args()
    campaign = load_campaign(args.campaign or default_campaign_path())
    reference = build_reference(campaign)
    model = campaign_model(campaign)
    q = model.full_coordinates(reference.q, reference.base)
    loads_s, plan_s = [], []
    for _ in range(args.repeats):
        start = time.perf_counter()
        loads = static_loads(model, q, campaign.rig.gravity_m_s2)
        mid = time.perf_counter()
        plan = plan_tensions(loads, reference.t_s, reference.units, campaign.rig.cables)
        loads_s.append(mid - start)
        plan_s.append(time.perf_counter() - mid)
    print(f"samples {reference.samples}, units {reference.units}, joints {len(plan.joint_names)}")
    print(f"static loads   median {statistics.median(loads_s):.3f} s")
    print(f"tension plan   median {statistics.median(plan_s):.3f} s")
    print(f"together       median {statistics.median(a + b for a, b in zip(loads_s, plan_s, strict=True)):.3f} s "
          "(budget 2 s)")
    limit = campaign.rig.cables.tension_rate_max_N_s
    for i, unit in enumerate(plan.units):
        print(f"unit {unit}: tension {plan.tension_N[:, i].min():.1f}–{plan.tension_N[:, i].max():.1f} N, "
              f"peak rate {np.abs(plan.rate_N_s[:, i]).max():.1f} N/s (limit {limit:g})")
    share = plan.tension_N.sum(axis=1) / plan.weight_N
    print(f"weight {plan.weight_N:.1f} N; the cables carry {100 * share.min():.1f}–{100 * share.max():.1f} %")
    worst, bare = plan.residual_Nm.max(), plan.gravity_Nm.max()
    print(f"largest joint moment: {worst:.1f} N·m with the cables, {bare:.1f} N·m without ({100 * worst / bare:.2f} %)")
    for j, name in enumerate(plan.joint_names):
        k = int(np.argmax(plan.residual_Nm[:, j]))
        print(f"  {name}: max {plan.residual_Nm[k, j]:.1f} N·m at {plan.t_s[k]:.2f} s "
              f"(without cables max {plan.gravity_Nm[:, j].max():.1f} N·m)")
    print(f"windows not feasible: {len(plan.windows())}")
    bound = plan_tensions(loads, reference.t_s, reference.units, campaign.rig.cables, tie_break=0.0)
    cost, least = (np.sqrt(np.sum(p.residual_Nm ** 2, axis=1)) for p in (plan, bound))
    print(f"against the untied plan (the bound): root squared moment at most {np.max(cost - least):.2e} N·m above it "
          f"(max {least.max():.1f} N·m); its peak rate {np.abs(bound.rate_N_s).max():.1f} N/s, "
          f"{len(bound.windows())} windows")


if __name__ == "__main__":
    main()
