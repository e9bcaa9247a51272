"""Issue 16's budgets, each stage measured alone and each command as a user runs it, against its
target: medians over ``--repeats``.

Stages (in this process, imports and the kernels' compilation done before timing):

- reference: keyframes → timed motion → Pinocchio FK, without the tension plan (≤ 0.5 s);
- tension plan: the cables' tensions over the reference (≤ 0.5 s more);
- collision check: the check of the reference without its plan (closed form, windows, peaks: the
  check's wall time less the plan's, the balance bound's LP running beside the plan's QP) (≤ 1.5 s);
- plan: the optimal-avoidance plan (``plan.wall_time_s``, its QP and assembly) (≤ 2 s);
- the balance bound's LP (``plan.bound_time_s``, Clarabel's time, in a thread beside the plan's QP;
  the issue sets it no budget of its own).

Commands (fresh processes, wall time; ``/usr/bin/time`` for the max RSS where it is there):

- ``gravcomp model`` (≤ 0.5 s), ``gravcomp reference -o F`` (≤ 1 s), ``gravcomp check -o DIR``
  (≤ 3.5 s); ``gravcomp check`` on a campaign ten times longer (its keyframes repeated ten times)
  (≤ 20 s, ≤ 500 MB); ``gravcomp rehearse --controllers mpc`` (≤ 5 s) and ``gravcomp rehearse``
  (≤ 10 s), with ``--quiet``.

    python bench/budgets.py [--repeats 3] [--skip-commands] [--skip-long | --only-long]
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _gravcomp() -> list[str]:
    exe = Path(sys.executable).with_name("gravcomp")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "gravcomp.cli"]


def _line(name: str, values: list[float], target: float, unit: str = "s") -> None:
    med = statistics.median(values)
    spread = f" (runs {', '.join(f'{v:.2f}' for v in values)})" if len(values) > 1 else ""
    print(f"{name:44s} {med:7.2f} {unit}{spread}; target ≤ {target:g} {unit}: {'met' if med <= target else 'NOT met'}",
          flush=True)


def stages(repeats: int) -> None:
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
    from gravcomp.pipeline.feasibility import check_campaign
    from gravcomp.pipeline.reference import (
        build_reference,
        campaign_keyframes,
        campaign_model,
        compute_reference,
        with_tensions,
    )
    from gravcomp.pipeline.timing import quintic_motion

    campaign = load_campaign(default_campaign_path())
    build_reference(campaign)   # warm: imports, Pinocchio's model, the caches
    ref_t, tension_t, check_t, plan_t, bound_t = [], [], [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        model = campaign_model(campaign)
        motion = quintic_motion(campaign_keyframes(campaign, model), campaign.rig.period_s)
        bare = compute_reference(model, motion, campaign.rig.period_s, campaign.rig.delay_s)
        ref_t.append(time.perf_counter() - start)
        start = time.perf_counter()
        reference = with_tensions(bare, campaign, model)
        tension_t.append(time.perf_counter() - start)
        check = check_campaign(campaign, reference)
        plan = check.plan.wall_time_s if check.plan is not None else 0.0
        bound = check.plan.bound_time_s if check.plan is not None else 0.0
        # check.wall_time_s is the collision check's with the plan (the bound's LP runs beside the
        # plan's QP, in a thread); the tension plan the check adds after it is the tension stage's again
        check_t.append(check.wall_time_s - plan)
        plan_t.append(plan)
        bound_t.append(bound)
    print(f"stages of the default campaign ({bare.samples} samples), in process:")
    _line("reference (keyframes → FK)", ref_t, 0.5)
    _line("tension plan", tension_t, 0.5)
    _line("collision check (without the plan)", check_t, 1.5)
    _line("plan", plan_t, 2.0)
    print(f"{'balance bound LP, beside the plan (no budget)':44s} {statistics.median(bound_t):7.2f} s")


def _timed(cmd: list[str], cwd: Path) -> tuple[float, float | None]:
    """(wall [s], max RSS [MB] or None) of one command, which must exit 0 or 1."""
    timer = Path("/usr/bin/time")
    use = timer.exists()
    rss_file = cwd / "rss.txt"
    full = ([str(timer), "-f", "%M", "-o", str(rss_file)] if use else []) + cmd
    start = time.perf_counter()
    proc = subprocess.run(full, cwd=cwd, capture_output=True, text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    rss = float(rss_file.read_text().split()[-1]) / 1024 if use else None
    return wall, rss


def _long_campaign(tmp: Path, times: int) -> Path:
    """A copy of the default campaign whose keyframes are its own repeated ``times`` times."""
    from gravcomp.pipeline.campaign import default_campaign_path

    src = default_campaign_path()
    with open(src.parent / "keyframes.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, first, rest = rows[0], rows[1], rows[2:]
    with open(tmp / "keyframes.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([header, first, *(rest * times)])
    text = src.read_text().replace('urdf = "../../urdf/', f'urdf = "{REPO}/urdf/')
    path = tmp / "campaign.toml"
    path.write_text(text)
    return path


def _bytecode() -> str:
    """Whether a fresh process reads the project's modules compiled (their ``__pycache__``) or
    compiles each from source: 0.1–0.2 s of a short command. Python writes that cache at the first
    import unless ``PYTHONDONTWRITEBYTECODE`` is set (as on this project's machine, where a fresh
    clone then compiles every module in every process)."""
    import importlib.util
    import os

    sources = [p for d in ("cli", "mpc", "pipeline") for p in (REPO / d).rglob("*.py")]
    cached = sum(Path(importlib.util.cache_from_source(str(p))).exists() for p in sources)
    unset = "PYTHONDONTWRITEBYTECODE" not in os.environ
    return (f"the project's bytecode: {cached} of {len(sources)} modules cached"
            f"{'' if unset else ', PYTHONDONTWRITEBYTECODE set (none is written)'}")


def commands(repeats: int, long: bool, short: bool = True) -> None:
    g = _gravcomp()
    print(f"commands, fresh processes (wall; max RSS); {_bytecode()}:")
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        for label, args, target in () if not short else (("gravcomp model", ["model"], 0.5),
                                    ("gravcomp reference", ["reference", "-o", str(tmp / "ref.csv")], 1.0),
                                    ("gravcomp check", ["check", "-o", str(tmp / "check")], 3.5),
                                    ("gravcomp rehearse --controllers mpc",
                                     ["rehearse", "--controllers", "mpc", "--quiet", "-o", str(tmp / "r1")], 5.0),
                                    ("gravcomp rehearse", ["rehearse", "--quiet", "-o", str(tmp / "r3")], 10.0)):
            _timed([*g, *args], tmp)   # the kernels' caches and the OS's file cache warm
            runs = [_timed([*g, *args], tmp) for _ in range(repeats)]
            _line(label, [w for w, _ in runs], target)
        if long:
            campaign = _long_campaign(tmp, 10)
            long_check = [*g, "check", str(campaign), "-o", str(tmp / "long")]
            runs = [_timed(long_check, tmp) for _ in range(max(1, repeats // 2))]
            _line("gravcomp check, ten times longer", [w for w, _ in runs], 20.0)
            rss = [r for _, r in runs if r is not None]
            if rss:
                _line("  its max RSS", rss, 500.0, "MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-commands", action="store_true")
    long = parser.add_mutually_exclusive_group()
    long.add_argument("--skip-long", action="store_true", help="not the ten-times-longer campaign's check")
    long.add_argument("--only-long", action="store_true", help="the ten-times-longer campaign's check alone")
    args = parser.parse_args()
    if args.only_long:
        commands(args.repeats, True, short=False)
        return
    stages(args.repeats)
    if not args.skip_commands:
        commands(args.repeats, not args.skip_long)


if __name__ == "__main__":
    main()
