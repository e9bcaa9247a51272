"""Search interface sites and rig widths for an N-point layout of an arm.

Prints, best first, the layouts whose best worst margin per sample (over the whole motion, Table 2
or ``--keyframes``, offsets within the travel) is largest while zero offsets collide somewhere (so
the plan must avoid), for ``--units`` interfaces chosen among the candidate sites (numbered in the
order given, or with ``--order x`` left to right at the start: unit 1 is the leftmost) and each
rig width and travel. Every candidate site's path is computed once (one Pinocchio FK pass); each
combination then costs only its per-sample closed form
(:meth:`gravcomp.pipeline.axes.UnitLayout.best_margin`). This is how the examples were found
(the five-point command in full in ``examples/five_point/README.md``):

    python bench/layouts.py --units 4                                    # examples/four_point
    python bench/layouts.py --units 5 --order x --keyframes examples/five_point/keyframes.csv \\
        --urdf urdf/space_arm_7dof_long.urdf --sites link2:0,link3:0,link3:0.65,...
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from pathlib import Path

SITES = (("link2", 0.0), ("link2", 0.3), ("link3", 0.0), ("link3", 0.35), ("sp1", 0.0), ("link4", 0.3),
         ("sp3", 0.0), ("link5", 0.0), ("sp5", 0.0), ("link7", 0.0), ("flange", 0.0))
"""Candidate interface sites of the default arm: a link and an offset along its x [m]."""

RIGS = ((1.0, 0.7), (0.8, 0.7), (0.6, 0.7), (0.6, 1.0), (0.5, 1.0))
"""Candidate rig widths G [m] and winch travels B [m] (the paper's is 1.0, 0.7)."""


def _pairs(text: str) -> tuple[tuple[str, float], ...]:
    return tuple((name, float(value)) for name, value in (item.split(":") for item in text.split(",")))


def main() -> None:
    import numpy as np

    from gravcomp.pipeline.axes import UnitLayout
    from gravcomp.pipeline.campaign import Interface, default_campaign_path, load_campaign
    from gravcomp.pipeline.collision import pair_boundaries
    from gravcomp.pipeline.reference import build_reference

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=4)
    parser.add_argument("--top", type=int, default=10)
    parser.add_argument("--urdf", type=Path, default=None, help="another arm (default: the campaign's)")
    parser.add_argument("--sites", default=None, help="LINK:DX,... candidate sites (default: the default arm's)")
    parser.add_argument("--rigs", default=None, help="G:B,... rig widths and travels [m] (default: five)")
    parser.add_argument("--keyframes", type=Path, default=None, help="another motion (default: Table 2)")
    parser.add_argument("--order", choices=("chain", "x"), default="chain",
                        help="number the chosen sites along the arm (chain) or left to right at the start (x)")
    parser.add_argument("--budget-s", type=float, default=600.0, help="stop the search after this [s]")
    args = parser.parse_args()
    sites = _pairs(args.sites) if args.sites else SITES
    rigs = tuple((float(G), B) for G, B in _pairs(args.rigs)) if args.rigs else RIGS
    base = load_campaign(default_campaign_path())
    if args.urdf is not None:
        base = dataclasses.replace(base, urdf_path=args.urdf.resolve())
    if args.keyframes is not None:
        base = dataclasses.replace(base, keyframes_path=args.keyframes.resolve())
    start = time.perf_counter()
    every = tuple(Interface(i + 1, link, (dx, 0.0, 0.0)) for i, (link, dx) in enumerate(sites))
    reference = build_reference(dataclasses.replace(base, interfaces=every, controller=dataclasses.replace(
        base.controller, q_diag=None, r_diag=None)))
    xc_all, z_all, vz_all = (reference.position[:, :, 0], reference.position[:, :, 2], reference.velocity[:, :, 2])
    rows, seen = [], 0
    for chosen in itertools.combinations(range(len(sites)), args.units):
        cols = list(chosen)
        if args.order == "x":
            cols.sort(key=lambda c: xc_all[0, c])
        layout = UnitLayout(tuple(range(1, args.units + 1)))
        xc = xc_all[:, cols]
        for G, B in rigs:
            winch = dataclasses.replace(base.rig.winch, travel_min_m=-B, travel_max_m=B)
            rig = dataclasses.replace(base.rig, collision_distance_m=G, slider_travel_m=B, winch=winch)
            f = pair_boundaries(z_all[:, cols], vz_all[:, cols], rig)
            zero = layout.margins(xc, np.zeros_like(xc), f).min()
            if zero < 0:
                rows.append((float(layout.best_margin(xc, f, B).min()), float(zero), G, B, [sites[c] for c in cols]))
        seen += 1
        if time.perf_counter() - start > args.budget_s:
            break
    rows.sort(key=lambda r: -r[0])
    print(f"{seen} site sets x {len(rigs)} rigs in {time.perf_counter() - start:.0f} s; best worst margin "
          f"(zero offsets collide), best first:")
    for margin, zero, G, B, chosen_sites in rows[: args.top]:
        print(f"  {1e3 * margin:7.1f} mm (zero offsets {1e3 * zero:7.1f} mm)  G {G} m, B {B} m: "
              + ", ".join(f"{link}+{dx:g}" for link, dx in chosen_sites))


if __name__ == "__main__":
    main()
