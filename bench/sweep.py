"""How fast sweeps run: wall time of ``--runs`` full-campaign MPC rehearsals on 1 and 2 workers,
on the local engine and on a local Dask cluster, the speed-up, and the projection to 200 runs.

    python bench/sweep.py                     # 8 runs per case, the whole default campaign
    python bench/sweep.py --runs 200 --engines local --jobs 2

Each case is a fresh sweep into a temporary folder (nothing resumed), nominal box, seed 1; the wall
time includes the engine's start (worker processes, the cluster) and the one reference and check
of the sweep. The projection to 200 runs is the time to the first finished run plus the pace
after it (:func:`timed`); with ``--runs 200`` it is the wall time. The speed-up is printed on the
wall times and on the projections to 200 runs (the sweep the target is for: the start, the same
on 1 worker and 2, weighs on a few runs' ratio). The machine has two cores and is shared: quote
the figures with that.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

TARGET_RUNS = 200
"""The issue's target: this many full-campaign MPC runs …"""
TARGET_S = 600.0
"""… in at most this [s] with two workers."""


def timed(engine: str, jobs: int, runs: int, window: tuple[float, float] | None) -> tuple[float, float]:
    """The sweep's wall time [s], and its projection to :data:`TARGET_RUNS` runs [s]: the time to
    the first finished run (the engine's start, the reference and the check, one run) plus the
    pace after it for the rest (a few runs' projection by wall / runs would count the start once a
    run)."""
    from gravcomp.mpc.sweep import SweepSpec, make_engine, run_sweep
    from gravcomp.mpc.sweep_space import default_vary
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign

    campaign = load_campaign(default_campaign_path())
    spec = SweepSpec(runs=runs, seed=1, vary=default_vary(), window_s=window, controllers=("mpc",),
                     campaign_sha256=campaign.sha256)
    finished: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = run_sweep(campaign, spec, Path(tmp), make_engine(engine, jobs),
                           progress=lambda done, total, note: finished.append(time.perf_counter() - start))
        wall = time.perf_counter() - start
    if result.negative_runs or result.stopped_runs:
        print(f"  ({engine}, {jobs}): {result.negative_runs} runs with a negative margin, "
              f"{result.stopped_runs} stopped")
    if runs >= TARGET_RUNS or len(finished) < 2:
        return wall, TARGET_RUNS * wall / runs
    return wall, finished[0] + (TARGET_RUNS - 1) * (finished[-1] - finished[0]) / (len(finished) - 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--engines", default="local,dask")
    parser.add_argument("--jobs", default="1,2")
    parser.add_argument("--window", default=None, metavar="START_S:END_S")
    args = parser.parse_args()
    window = None if args.window is None else tuple(float(v) for v in args.window.split(":"))
    print(f"{'engine':>7} {'jobs':>4} {'runs':>5} {'wall s':>8} {'s/run':>7} {'200 runs s':>10}")
    walls: dict[tuple[str, int], float] = {}
    projections: dict[tuple[str, int], float] = {}
    for engine in args.engines.split(","):
        for jobs in (int(j) for j in args.jobs.split(",")):
            wall, projected = timed(engine, jobs, args.runs, window)
            walls[engine, jobs], projections[engine, jobs] = wall, projected
            print(f"{engine:>7} {jobs:>4} {args.runs:>5} {wall:>8.1f} {wall / args.runs:>7.2f} "
                  f"{projected:>10.0f}", flush=True)
    for engine in args.engines.split(","):
        if (engine, 1) in walls and (engine, 2) in walls:
            ratio = projections[engine, 1] / projections[engine, 2]
            print(f"{engine}: speed-up of 2 workers over 1: {walls[engine, 1] / walls[engine, 2]:.2f}x in wall time "
                  f"(the sweep's start, about 5 s, counted in both), {ratio:.2f}x for {TARGET_RUNS} runs (target 1.7x)")
        if (engine, 2) in walls:
            projected = projections[engine, 2]
            what = "took" if args.runs == TARGET_RUNS else "projected at"
            print(f"{engine}: {TARGET_RUNS} runs with 2 workers {what} {projected:.0f} s against "
                  f"{TARGET_S:.0f} s: {'met' if projected <= TARGET_S else 'NOT met'}")


if __name__ == "__main__":
    main()
