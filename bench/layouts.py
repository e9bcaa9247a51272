"""Search interface sites and rig widths for an N-point layout of the default arm.

Prints, best first, the layouts whose best worst margin per sample (over the whole Table 2 motion,
offsets within the travel) is largest while zero offsets collide somewhere (so the plan must
avoid), for ``--units`` interfaces chosen among the candidate sites and each rig width and
travel. This is how ``examples/four_point`` was found:

    python bench/layouts.py --units 4
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

from gravcomp.pipeline.campaign import Interface, default_campaign_path, load_campaign
from gravcomp.pipeline.feasibility import check_units
from gravcomp.pipeline.reference import build_reference

SITES = (("link2", 0.0), ("link2", 0.3), ("link3", 0.0), ("link3", 0.35), ("sp1", 0.0), ("link4", 0.3),
         ("sp3", 0.0), ("link5", 0.0), ("sp5", 0.0), ("link7", 0.0), ("flange", 0.0))
"""Candidate interface sites: a link of the default arm and an offset along its x [m]."""

RIGS = ((1.0, 0.7), (0.8, 0.7), (0.6, 0.7), (0.6, 1.0), (0.5, 1.0))
"""Candidate rig widths G [m] and winch travels B [m] (the paper's is 1.0, 0.7)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=4)
    parser.add_argument("--top", type=int, default=10)
    parser.add_argument("--budget-s", type=float, default=600.0, help="stop the search after this [s]")
    args = parser.parse_args()
    base = load_campaign(default_campaign_path())
    rows, start, seen = [], time.perf_counter(), 0
    for sites in itertools.combinations(SITES, args.units):
        interfaces = tuple(Interface(i + 1, link, (dx, 0.0, 0.0)) for i, (link, dx) in enumerate(sites))
        campaign = dataclasses.replace(base, interfaces=interfaces)
        reference = build_reference(campaign)
        for G, B in RIGS:
            winch = dataclasses.replace(campaign.rig.winch, travel_min_m=-B, travel_max_m=B)
            rig = dataclasses.replace(campaign.rig, collision_distance_m=G, slider_travel_m=B, winch=winch)
            result = check_units(reference, rig, plan=False)
            if result.needs_avoidance:
                rows.append((result.min_margin_m, G, B, sites))
        seen += 1
        if time.perf_counter() - start > args.budget_s:
            break
    rows.sort(key=lambda r: -r[0])
    print(f"{seen} site sets x {len(RIGS)} rigs in {time.perf_counter() - start:.0f} s; best worst margin "
          f"(zero offsets collide), best first:")
    for margin, G, B, sites in rows[: args.top]:
        print(f"  {1e3 * margin:7.1f} mm  G {G} m, B {B} m: " + ", ".join(f"{link}+{dx:g}" for link, dx in sites))


if __name__ == "__main__":
    main()
