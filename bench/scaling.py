"""How the MPC scales with the number of units and the horizon: step time p50/p99 and the whole
closed-loop rehearsal for N units and horizons, with the growth exponents.

No arm layout of the default arm fits five or more interfaces, so the references are synthetic:
unit j follows the Table 2 interface path ``j mod 2`` (units 1 and 3 of the default campaign, which
cross each other in x), copy ``j div 2`` shifted in x by ``--group-spacing-m`` (6 m: each copy's
pair needs avoidance as Table 2's does, neighbouring copies never come within reach of each
other). Copies of two, not three: for five or more units every middle unit k bounds the worst
margin by the mean of its two gaps, whatever the travel (``examples/five_point/README.md``), and
a whole copy of Table 2's three in the middle (N ≥ 7) has both of them negative where its units
cross (−241.8 mm in the first 60 s). The beams' travel is
widened to cover the copies; every other rig and controller setting is the default campaign's
(Table 3's weights, by kind).
Each case plans the offsets (:func:`gravcomp.pipeline.feasibility.check_units`) and rehearses the
MPC alone on the default simulated rig; the step times are the loop's own per-step wall times
(medians and 99th percentiles over the run; the machine is shared and noisy).

    python bench/scaling.py                      # N = 3, 4, 5, 6, 8; horizons 10, 20, 40
    python bench/scaling.py --units 6 --horizons 10 --seconds 332
    python bench/scaling.py --figure scaling.png

Prints one row per case, then the least-squares slopes of log p50 against log N (per horizon) and
against log horizon (per N), and whether N = 6 at horizon 10 meets the target p99 ≤ 1 ms.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

TARGET_P99_MS = 1.0
"""The issue's target: a step p99 of at most this for N = 6 at horizon 10 [ms]."""

GROUP = 2
"""Units per shifted copy of the Table 2 paths (the first two interfaces')."""

BEAM_REACH_M = 1.0
"""The widened beam travel reaches this beyond the outermost interface [m]."""


def synthetic(n_units: int, seconds: float, spacing_m: float):
    """(campaign, reference) of n units on shifted copies of the Table 2 interface paths."""
    from gravcomp.pipeline.campaign import Interface, default_campaign_path, load_campaign
    from gravcomp.pipeline.reference import Reference, build_reference

    base = load_campaign(default_campaign_path())
    ref3 = build_reference(base)
    K = min(ref3.samples, round(seconds / base.rig.period_s) + 1)
    pos = np.zeros((K, n_units, 3))
    vel = np.zeros((K, n_units, 3))
    for j in range(n_units):
        pos[:, j] = ref3.position[:K, j % GROUP]
        pos[:, j, 0] += spacing_m * (j // GROUP)
        vel[:, j] = ref3.velocity[:K, j % GROUP]
    units = tuple(range(1, n_units + 1))
    interfaces = tuple(Interface(u, f"copy{(u - 1) // GROUP}_{base.interfaces[(u - 1) % GROUP].link}") for u in units)
    beam = dataclasses.replace(base.rig.beam, travel_min_m=float(pos[:, :, 0].min() - BEAM_REACH_M),
                               travel_max_m=float(pos[:, :, 0].max() + BEAM_REACH_M))
    by_kind = dataclasses.replace(base.controller, q_diag=None, r_diag=None)   # Table 3's weights, by kind
    campaign = dataclasses.replace(base, interfaces=interfaces, rig=dataclasses.replace(base.rig, beam=beam),
                                   controller=by_kind)
    reference = Reference(t_s=ref3.t_s[:K], q=ref3.q[:K], base=ref3.base[:K], position=pos, velocity=vel,
                          period_s=ref3.period_s, delay_s=ref3.delay_s, mode="synthetic", units=units)
    return campaign, reference


def run_case(n_units: int, horizon: int, seconds: float, spacing_m: float) -> dict:
    import gravcomp
    from gravcomp.pipeline.feasibility import check_units

    campaign, reference = synthetic(n_units, seconds, spacing_m)
    campaign = dataclasses.replace(campaign, controller=dataclasses.replace(campaign.controller,
                                                                            horizon_steps=horizon))
    start = time.perf_counter()
    check = check_units(reference, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    plan_s = time.perf_counter() - start
    start = time.perf_counter()
    result = gravcomp.rehearse(campaign, ["mpc"], reference=reference, feasibility=check)
    total_s = time.perf_counter() - start
    m = result.runs["mpc"].metrics
    return {"units": n_units, "horizon": horizon, "steps": m.steps, "p50_ms": m.step_time_ms.p50,
            "p99_ms": m.step_time_ms.p99, "loop_s": m.wall_time_s, "rehearsal_s": total_s, "plan_s": plan_s,
            "fast_share": m.solver.fast_path_share, "min_margin_mm": min(m.min_margin_mm.values()),
            "best_mm": 1e3 * check.min_margin_m, "stopped": m.protective_stop is not None,
            "negative": m.negative_margin_samples, "variables": 0}


def slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x (nan with fewer than two points)."""
    if len(x) < 2:
        return math.nan
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def figure(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    fig, ax = plt.subplots(figsize=(7, 5))
    for i, h in enumerate(sorted({r["horizon"] for r in rows})):
        sel = [r for r in rows if r["horizon"] == h]
        n = [r["units"] for r in sel]
        ax.loglog(n, [r["p50_ms"] for r in sel], "o-", color=f"C{i}", label=f"p50, horizon {h}")
        ax.loglog(n, [r["p99_ms"] for r in sel], "s--", color=f"C{i}", label=f"p99, horizon {h}")
    ax.set_xticks(sorted({r["units"] for r in rows}))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.axhline(TARGET_P99_MS, color="k", lw=0.8, ls=":", label="target p99 (N = 6, horizon 10)")
    ax.set(xlabel="units N", ylabel="MPC step [ms]", title="MPC step time against units and horizon")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", default="3,4,5,6,8", help="numbers of units (default: %(default)s)")
    parser.add_argument("--horizons", default="10,20,40", help="MPC horizons [periods] (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="campaign length rehearsed, from the start of Table 2 [s] (default: %(default)s)")
    parser.add_argument("--group-spacing-m", type=float, default=6.0)
    parser.add_argument("--figure", default=None, help="write the log-log figure here (PNG)")
    args = parser.parse_args()
    units = [int(u) for u in args.units.split(",")]
    horizons = [int(h) for h in args.horizons.split(",")]
    print(f"{'N':>3} {'hor':>4} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} {'loop s':>7} {'rehearse s':>10} "
          f"{'plan s':>7} {'fast %':>7} {'min mm':>8} {'best mm':>8} stop neg")
    rows = []
    for h in horizons:
        for n in units:
            r = run_case(n, h, args.seconds, args.group_spacing_m)
            rows.append(r)
            print(f"{n:>3} {h:>4} {r['steps']:>6} {r['p50_ms']:>8.3f} {r['p99_ms']:>8.3f} {r['loop_s']:>7.1f} "
                  f"{r['rehearsal_s']:>10.1f} {r['plan_s']:>7.1f} {100 * r['fast_share']:>7.1f} "
                  f"{r['min_margin_mm']:>8.1f} {r['best_mm']:>8.1f} {'yes' if r['stopped'] else 'no':>4} "
                  f"{r['negative']:>3}", flush=True)
    print()
    for h in horizons:
        sel = [r for r in rows if r["horizon"] == h]
        print(f"horizon {h}: p50 ~ N^{slope([r['units'] for r in sel], [r['p50_ms'] for r in sel]):.2f}, "
              f"p99 ~ N^{slope([r['units'] for r in sel], [r['p99_ms'] for r in sel]):.2f}")
    for n in units:
        sel = [r for r in rows if r["units"] == n]
        print(f"N = {n}: p50 ~ horizon^{slope([r['horizon'] for r in sel], [r['p50_ms'] for r in sel]):.2f}")
    target = [r for r in rows if r["units"] == 6 and r["horizon"] == 10]
    if target:
        p99 = target[0]["p99_ms"]
        print(f"target N = 6, horizon 10: p99 {p99:.3f} ms against {TARGET_P99_MS} ms: "
              f"{'met' if p99 <= TARGET_P99_MS else 'NOT met'}")
    if args.figure:
        figure(rows, args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
