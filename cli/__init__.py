"""The ``gravcomp`` command.

``build_parser()`` builds the argument parser; ``main(argv=None) -> int`` runs one command and
returns its exit code: 0 success, 1 a check that did not pass, 2 bad input (one line on stderr
naming the file and the row, column or key, no traceback, nothing written). ``--debug`` shows the
traceback. Heavy imports (Pinocchio, toppra, Clarabel, matplotlib) happen inside the commands.

OpenBLAS runs single-threaded in the command and the processes it starts (``OPENBLAS_NUM_THREADS``
set to 1 before NumPy loads, unless already set): every matrix here is small, and its threads
spinning for work took the cores from the plan's QP, the threads beside it and a rehearsal's
workers (``gravcomp check`` 4.87 s to 4.40 s, medians of 5, ``bench/budgets.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before NumPy, which the next imports load

from gravcomp._version import __version__
from gravcomp.mpc.interface import CONTROLLERS
from gravcomp.mpc.sweep_space import PARAMETERS as SWEEP_PARAMETERS
from gravcomp.pipeline.axes import THREE_UNITS
from gravcomp.pipeline.campaign import PRESETS

if TYPE_CHECKING:
    from gravcomp.mpc.metrics import Metrics

EXIT_OK = 0
EXIT_FAILED_CHECK = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse with our one-line error format and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"gravcomp: error: command line: {message}\n")


def _campaign_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", nargs="?", type=Path, help="campaign TOML (default: the embedded Table 2 campaign)")


def _quiet_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars (errors and results are printed)")


def _retime_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--retime", choices=("keyframes", "toppra"),
                   help="timing mode (default: the campaign's timing.mode)")


EXIT_CODES = ("exit codes: 0 success; 1 a check that did not pass (NOT FEASIBLE, a collision, a sweep run "
              "with a negative margin); 2 bad input (one line naming the file and the row, column or key; "
              "nothing written); 130/143 interrupted (earlier outputs intact)")
"""What every command's ``--help`` ends with."""

PRESET_HELP = ("tracking-priority (the units track their interfaces first and the winch offsets follow the "
               "plan) or paper (the seed paper's Table 3: zero references for the offsets and balance states); "
               "default: the campaign's controller.preset")


def _ending(*examples: str) -> dict[str, Any]:
    """The keywords that end a parser's ``--help`` with ``examples`` and the exit codes (kept as
    written: a raw epilog)."""
    import textwrap

    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples) + "\n\n" + textwrap.fill(EXIT_CODES, 79)
    return {"epilog": epilog, "formatter_class": argparse.RawDescriptionHelpFormatter}


def build_parser() -> argparse.ArgumentParser:
    """The ``gravcomp`` argument parser with all its subcommands."""
    parser = _Parser(prog="gravcomp", description="Ground-test toolkit for a multi-point "
                     "suspension gravity-compensation rig: reference, feasibility, rehearsal. SI units "
                     "throughout (every option says its unit).",
                     **_ending("gravcomp check                      # the embedded Table 2 campaign",
                               "gravcomp rehearse my/campaign.toml -o out"))
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("--version", action="version", version=f"gravcomp {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    ref = sub.add_parser("reference", help="keyframes → suspension-interface reference CSV",
                         **_ending("gravcomp reference my/campaign.toml -o out/reference.csv --retime toppra"))
    _campaign_arg(ref)
    ref.add_argument("-o", "--output", type=Path, default=Path("gravcomp-out/reference.csv"),
                     help="reference CSV to write (default: %(default)s); a .meta.json goes beside it")
    _retime_arg(ref)
    _quiet_arg(ref)
    ref.set_defaults(func=_cmd_reference)

    chk = sub.add_parser("check", help="can the rig follow the reference without its mechanisms colliding?",
                         **_ending("gravcomp check my/campaign.toml -o out/check",
                                   "gravcomp check --reference out/reference.csv --campaign my/campaign.toml"))
    _campaign_arg(chk)
    chk.add_argument("--reference", type=Path, help="a reference CSV (from gravcomp reference) to check "
                     "instead of computing one; needs --campaign")
    chk.add_argument("--campaign", dest="campaign_opt", type=Path, metavar="CAMPAIGN",
                     help="the campaign of --reference")
    chk.add_argument("-o", "--output", type=Path, default=Path("gravcomp-out/check"),
                     help="directory for report.md, report.json and figures (default: %(default)s)")
    _retime_arg(chk)
    _quiet_arg(chk)
    chk.set_defaults(func=_cmd_check)

    plc = sub.add_parser("place", help="search the arm's mount pose (yaw, x, z) for the largest worst margin",
                         **_ending("gravcomp place my/campaign.toml --yaw-steps 72 --write placed.toml"))
    _campaign_arg(plc)
    plc.add_argument("--yaw-steps", type=int, default=360, help="yaw angles over a full turn (default: %(default)s)")
    plc.add_argument("--grid", type=int, default=5, help="x and z positions per axis (default: %(default)s)")
    plc.add_argument("--span-m", type=float, default=1.0,
                     help="x and z searched within ± this of the campaign's mount [m] (default: %(default)s)")
    plc.add_argument("--top", type=int, default=5, help="candidates to print (default: %(default)s)")
    plc.add_argument("--write", type=Path, metavar="OUT.toml",
                     help="write a copy of the campaign with the best mount")
    _quiet_arg(plc)
    plc.set_defaults(func=_cmd_place)

    mdl = sub.add_parser("model", help="design review of the state-extended model and the MPC",
                         **_ending("gravcomp model my/campaign.toml --json"))
    _campaign_arg(mdl)
    mdl.add_argument("--json", action="store_true", help="print JSON (default: a readable summary)")
    mdl.add_argument("--preset", choices=PRESETS, help=PRESET_HELP)
    mdl.set_defaults(func=_cmd_model)

    reh = sub.add_parser("rehearse", help="closed-loop rehearsal of the whole campaign",
                         **_ending("gravcomp rehearse my/campaign.toml -o out --controllers mpc,pid",
                                   "gravcomp rehearse --fault stuck-axis@18:20 --fault delay-mismatch"))
    _campaign_arg(reh)
    reh.add_argument("-o", "--output", type=Path, default=Path("gravcomp-out"),
                     help="output directory; the check writes into DIR/check/, each controller into "
                     "DIR/<name>/, the comparison beside them; they replace an earlier run's together "
                     "(other files in DIR are kept) (default: %(default)s)")
    reh.add_argument("--preset", choices=PRESETS, help=PRESET_HELP)
    reh.add_argument("--controllers", default=",".join(CONTROLLERS),
                     help="comma-separated, of mpc, pid, reactive, spread (default: %(default)s)")
    reh.add_argument("--animate", nargs="?", const=True, default=False, metavar="CONTROLLER",
                     help="also write DIR/<name>/topview.gif, the rig seen from above, for every controller (or "
                     "only CONTROLLER); embedded in report.html (give the campaign before it)")
    reh.add_argument("--fault", action="append", default=[], metavar="NAME[@START_S[:END_S]]",
                     help="inject a fault (repeatable; times in s, default a 2 s window): dropout, noise-burst, "
                     "stuck-axis, delay-mismatch, "
                     "slow-axis, solver-fail, reference-jump; also [[faults]] in the campaign")
    reh.add_argument("--jobs", type=int, default=None,
                     help="processes the controllers and the outputs run in side by side (default: the cores; "
                     "1: one after the other; the same results either way)")
    _retime_arg(reh)
    _quiet_arg(reh)
    reh.set_defaults(func=_cmd_rehearse)

    swp = sub.add_parser("sweep", help="Monte-Carlo rehearsals over the rig's imperfections",
                         **_ending("gravcomp sweep --runs 200 --jobs 2 -o out/sweep",
                                   "gravcomp sweep --runs 8 --window 0:40 --vary delay_s=0:0.04 --engine dask"))
    _campaign_arg(swp)
    swp.add_argument("--runs", type=int, default=20, help="number of runs (default: %(default)s)")
    swp.add_argument("--seed", type=int, default=1, help="seed of the design and the plants (default: %(default)s)")
    swp.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI",
                     help="a plant or arm parameter and its range, SI units as its name says (repeatable; default: "
                     "every one over the nominal box: " + ", ".join(SWEEP_PARAMETERS) + ")")
    swp.add_argument("--window", default=None, metavar="START_S:END_S",
                     help="rehearse this part of the campaign [s]; end it where the arm is at rest")
    swp.add_argument("--controllers", default="mpc", help="comma-separated (default: %(default)s)")
    swp.add_argument("--design", choices=("lhs", "sobol"), default="lhs", help="space-filling design (default: lhs)")
    swp.add_argument("--jobs", type=int, default=None, help="workers (default: the cores)")
    swp.add_argument("--engine", default="local", help="local, dask (a local cluster) or dask://HOST:PORT")
    swp.add_argument("-o", "--output", type=Path, default=Path("gravcomp-out/sweep"),
                     help="DIR: runs.csv streams there, a rerun with the same arguments resumes; report.md, "
                     "report.html, sweep.json and worst_margin.png at the end (default: %(default)s)")
    _quiet_arg(swp)
    swp.set_defaults(func=_cmd_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gravcomp`` with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Errors are one line on stderr (warnings raised before them are dropped; after a success
    each distinct warning is one line). SIGINT exits 130 and SIGTERM 143, both after removing
    every temporary file, with the earlier outputs intact (an interrupt Python swallows, inside a
    finaliser, still stops the run before it replaces any output).
    """
    import signal
    import threading
    import warnings

    from gravcomp.pipeline.errors import GravcompError, Interrupted
    from gravcomp.pipeline.files import interrupt, reset_interrupts, run_interruptible, swapped

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:   # bare ``gravcomp``: what it can do
        parser.print_help()
        return EXIT_OK
    reset_interrupts()
    previous = None
    hook = sys.unraisablehook
    if threading.current_thread() is threading.main_thread():
        previous = (signal.signal(signal.SIGINT, interrupt), signal.signal(signal.SIGTERM, interrupt))

        def quiet(unraisable) -> None:   # an interrupt swallowed in a finaliser: remembered, not printed
            if not isinstance(unraisable.exc_value, Interrupted):
                hook(unraisable)

        sys.unraisablehook = quiet
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = run_interruptible(args.func, args)
        for message in dict.fromkeys(str(w.message).splitlines()[0] for w in caught if str(w.message)):
            print(f"gravcomp: warning: {message}", file=sys.stderr)
        return code
    except GravcompError as exc:
        if args.debug:
            raise
        print(f"gravcomp: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:   # the reader of our output left (``gravcomp check | head``)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        if args.debug:
            raise
        target = exc.filename or getattr(args, "output", None) or getattr(args, "write", None)
        where = f"{target}: " if target else ""
        print(f"gravcomp: error: {where}cannot be written ({exc.strerror or exc}); nothing written", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        term = isinstance(exc, Interrupted) and exc.signum == signal.SIGTERM
        what = ("after its outputs were complete" if swapped() else "; earlier outputs left as they were")
        print(f"gravcomp: {'terminated' if term else 'interrupted'} {what}".replace(" ;", ";"), file=sys.stderr)
        return 143 if term else 130
    finally:
        if previous is not None and argv is None:   # the process exits next: a late signal changes nothing
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        elif previous is not None:
            signal.signal(signal.SIGINT, previous[0])
            signal.signal(signal.SIGTERM, previous[1])
            sys.unraisablehook = hook


def _load_campaign(path: Path | None):
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign

    return load_campaign(path if path is not None else default_campaign_path())


def _check_output_dir(path: Path) -> None:
    """Fail early, before any work, if the directory that will hold ``path`` cannot be made or
    written: its nearest existing ancestor must be a writable directory. Nothing is created."""
    import os

    from gravcomp.pipeline.errors import InputError

    ancestor = path.parent if str(path.parent) else Path(".")
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(path, "", f"cannot create its directory: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(path, "", f"cannot write in {ancestor} (permission denied)")


def _check_outputs(outputs: list[Path], inputs: list[Path], option: str = "-o") -> None:
    """Fail early, before any work: no output file (given by ``option``) is one of the ``inputs``,
    an existing folder or an existing file that is not a regular one (a device), and each output's
    directory can be made and written."""
    from gravcomp.pipeline.errors import InputError
    from gravcomp.pipeline.files import refuse_inputs, refuse_special

    refuse_inputs(outputs, inputs, ("command line", option))
    for path in outputs:
        if path.is_dir():
            raise InputError("command line", option, f"a file to write, {path} is a directory")
        refuse_special(path)
        _check_output_dir(path)


def _output_folder(path: Path) -> None:
    """``-o`` names a folder: it must be a directory if it exists."""
    from gravcomp.pipeline.errors import InputError

    if path.exists() and not path.is_dir():
        raise InputError("command line", "-o", f"a directory, {path} is not one")


def _prepare_output_dir(path: Path) -> None:
    """Create the directory that will hold ``path`` (just before writing)."""
    from gravcomp.pipeline.errors import InputError

    _check_output_dir(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path, "", f"cannot create its directory ({exc.strerror})") from None


def _cmd_reference(args: argparse.Namespace) -> int:
    from gravcomp.pipeline.progress import Progress
    from gravcomp.pipeline.reference import build_reference, meta_path, reference_meta, write_reference

    campaign = _load_campaign(args.campaign)
    _check_outputs([args.output, meta_path(args.output)], _campaign_inputs(campaign))
    bar = Progress("reference", quiet=args.quiet)
    try:
        reference = build_reference(campaign, args.retime, progress=bar)
    finally:
        bar.close()
    _prepare_output_dir(args.output)
    write_reference(reference, args.output, reference_meta(reference, campaign))
    print(summarise_reference(reference, args.output))
    return EXIT_OK


def summarise_reference(reference, path: Path) -> str:
    """One line: duration, samples, workspace of each interface [mm], peak interface speed."""
    import numpy as np

    parts = []
    for i, unit in enumerate(reference.units):
        x, z = reference.position[:, i, 0] * 1e3, reference.position[:, i, 2] * 1e3
        parts.append(f"sp{unit} x [{x.min():.0f}, {x.max():.0f}] z [{z.min():.0f}, {z.max():.0f}]")
    speed = np.linalg.norm(reference.velocity[:, :, [0, 2]], axis=2)
    k, j = np.unravel_index(np.argmax(speed), speed.shape)      # the sample and unit of the peak
    return (f"reference ({reference.mode}): {reference.duration_s:.2f} s, {reference.samples} samples; "
            f"workspace mm: {'; '.join(parts)}; peak interface speed {1e3 * speed[k, j]:.0f} mm/s "
            f"(sp{reference.units[j]} at {reference.t_s[k]:.2f} s) -> {path}")


def _cmd_check(args: argparse.Namespace) -> int:
    from gravcomp.pipeline.errors import InputError
    from gravcomp.pipeline.feasibility import check_campaign
    from gravcomp.pipeline.feasibility_report import early_pngs, verdict_line, write_report
    from gravcomp.pipeline.progress import Progress
    from gravcomp.pipeline.reference import build_reference, check_reference, load_reference

    if args.reference is not None:
        if args.campaign_opt is None or args.campaign is not None:
            raise InputError("command line", "--reference", "together with --campaign CAMPAIGN (and no positional "
                             "campaign)")
        campaign = _load_campaign(args.campaign_opt)
        reference = load_reference(args.reference, campaign.rig.delay_s)
        check_reference(reference, campaign, args.reference)
    else:
        if args.campaign_opt is not None and args.campaign is not None:
            raise InputError("command line", "--campaign", "either a positional campaign or --campaign, not both")
        campaign = _load_campaign(args.campaign if args.campaign is not None else args.campaign_opt)
        bar = Progress("reference", quiet=args.quiet)
        try:
            # the tension plan comes with the check, beside its QP (the same plan)
            reference = build_reference(campaign, args.retime, progress=bar, tensions=False)
        finally:
            bar.close()
    from gravcomp.pipeline.feasibility_report import FIGURES

    inputs = _campaign_inputs(campaign) + ([args.reference] if args.reference is not None else [])
    _output_folder(args.output)
    if campaign.layout != THREE_UNITS:   # any number of units: the per-sample check and the plan
        return _check_units(campaign, reference, args.output, inputs, args.quiet)
    from gravcomp.pipeline.feasibility_report import GRAVITY_FIGURES

    _check_outputs([args.output / n for n in ("report.md", "report.json", *FIGURES, *GRAVITY_FIGURES)], inputs)
    drawn: dict[str, bytes] = {}   # the figures that do not depend on the plan, drawn beside its QP
    with Progress("check", quiet=args.quiet) as bar:
        bar.stage(0, 2, "the plan and the tensions")
        result = check_campaign(campaign, reference,
                                beside=(lambda gravity: drawn.update(early_pngs(reference, campaign, gravity)),))
        bar.stage(1, 2, "the report and its figures")
        _prepare_output_dir(args.output / "report.json")
        data = write_report(result, campaign, args.output, args.reference, images=drawn)
    print(verdict_line(data))
    print(f"report: {args.output / 'report.md'}")
    return EXIT_OK if data["feasible"] else EXIT_FAILED_CHECK


def _check_units(campaign, reference, output: Path, inputs: list[Path], quiet: bool = False) -> int:
    from gravcomp.pipeline.feasibility import check_campaign_units
    from gravcomp.pipeline.feasibility_report import REPORT_DPI
    from gravcomp.pipeline.files import pngs
    from gravcomp.pipeline.gravity_report import FIGURES as GRAVITY_FIGURES
    from gravcomp.pipeline.gravity_report import gravity_figures
    from gravcomp.pipeline.progress import Progress
    from gravcomp.pipeline.units_report import FIGURES, units_verdict, write_units_report

    _check_outputs([output / n for n in ("report.md", "report.json", *FIGURES, *GRAVITY_FIGURES)], inputs)
    with Progress("check", quiet=quiet) as bar:
        bar.stage(0, 2, "the plan and the tensions")
        drawn: dict[str, bytes] = {}   # the gravity section's figures, drawn beside the plan's QP
        result = check_campaign_units(
            campaign, reference, beside=(lambda gravity: drawn.update(pngs(gravity_figures(gravity), REPORT_DPI)),))
        bar.stage(1, 2, "the report and its figures")
        _prepare_output_dir(output / "report.json")
        data = write_units_report(result, campaign, output, images=drawn)
    print(units_verdict(result))
    print(f"report: {output / 'report.md'}")
    return EXIT_OK if data["feasible"] else EXIT_FAILED_CHECK


def _cmd_place(args: argparse.Namespace) -> int:
    import math

    from gravcomp.pipeline.placement import search_placement, write_placed_campaign
    from gravcomp.pipeline.progress import Progress

    campaign = _load_campaign(args.campaign)
    if args.write is not None:
        _check_outputs([args.write], _campaign_inputs(campaign), "--write")
    bar = Progress("place", quiet=args.quiet)
    try:
        search = search_placement(campaign, args.yaw_steps, args.grid, args.span_m, progress=bar,
                                  where=("command line", "--yaw-steps/--grid/--span-m"))
    finally:
        bar.close()
    print(f"{len(search.candidates)} mount poses ({search.yaw_steps} yaws x {search.grid}x{search.grid} x, z) "
          f"in {search.wall_time_s:.1f} s; best first:")
    print("  yaw [deg]   x [mm]   z [mm]   worst margin [mm]   balance deficit [mm]   travel left [mm]")
    for c in search.candidates[: max(1, args.top)]:
        print(f"  {math.degrees(c.yaw_rad):9.1f} {1e3 * c.x_m:8.0f} {1e3 * c.z_m:8.0f} {1e3 * c.min_margin_m:19.1f} "
              f"{1e3 * c.balance_deficit_m:22.1f} {1e3 * c.travel_margin_m:18.0f}")
    current = [c for c in search.candidates
               if abs(c.x_m - campaign.mount.x_m) < 1e-12 and abs(c.z_m - campaign.mount.z_m) < 1e-12]
    here = min(current, key=lambda c: abs(math.remainder(c.yaw_rad - campaign.mount.yaw_rad, 2 * math.pi)))
    print(f"  current mount (yaw {math.degrees(campaign.mount.yaw_rad):.1f} deg): worst margin "
          f"{1e3 * here.min_margin_m:.1f} mm (nearest searched yaw {math.degrees(here.yaw_rad):.1f} deg)")
    if search.best.min_margin_m < 0.0:
        print(f"NOT FEASIBLE at every mount searched: the best worst margin is {1e3 * search.best.min_margin_m:.1f} mm "
              f"(yaw {math.degrees(search.best.yaw_rad):.1f} deg); search more yaws (--yaw-steps), a wider span "
              "(--span-m), or other interfaces" + ("; nothing written" if args.write is not None else ""))
        return EXIT_FAILED_CHECK
    if args.write is not None:
        _prepare_output_dir(args.write)
        write_placed_campaign(campaign, search.best, args.write)
        print(f"wrote {args.write}")
    return EXIT_OK


def _cmd_model(args: argparse.Namespace) -> int:
    import json

    from gravcomp.mpc.review import design_review

    campaign = _load_campaign(args.campaign)
    review = design_review(campaign, args.preset)
    if args.json:
        print(json.dumps(review, indent=1))
    else:
        ranks = review["controllability_rank"]
        eig = review["closed_loop_eigenvalues_abs_max"]
        outputs = review["output_states"]
        print(f"state-extended model of units {', '.join(map(str, review['units']))}: {review['nx']} states, "
              f"{review['nu']} inputs, N = {review['horizon']}, T = {review['period_s']} s, "
              f"tau = {review['delay_s']} s, preset {review['preset']}")
        print(f"controllability rank: extended {ranks['extended']} of {ranks['extended_states']}, original "
              f"{ranks['original']} of {ranks['original_states']} (states {review['nu'] + 1}-{review['nx']}, "
              f"{', '.join(outputs)}, are outputs of states 1-{review['nu']} and f)")
        print(f"QP: {review['qp_variables']} variables, {review['qp_rows']} inequality rows; "
              f"unconstrained closed loop: largest |eigenvalue| {eig:.6f}")
        print("use --json for A, B, Ad, Bd, the disturbance gain, H and every eigenvalue")
    return EXIT_OK


def _campaign_inputs(campaign) -> list[Path]:
    return [campaign.path, campaign.urdf_path, campaign.keyframes_path]


def _cmd_rehearse(args: argparse.Namespace) -> int:
    import os
    from contextlib import nullcontext

    from gravcomp.mpc.faults import jumped_reference
    from gravcomp.mpc.sweep import check_jobs
    from gravcomp.mpc.workers import WORKER_NICENESS, Workers
    from gravcomp.mpc.workflow import (
        check_any,
        check_fault_windows,
        output_entries,
        rehearse,
        start_check_report,
        verdict_of_check,
    )
    from gravcomp.pipeline.campaign import parse_fault
    from gravcomp.pipeline.errors import InputError
    from gravcomp.pipeline.files import StagedFolder, refuse_inputs
    from gravcomp.pipeline.progress import Progress
    from gravcomp.pipeline.reference import build_reference

    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONTROLLERS]
    if not names or unknown or len(set(names)) != len(names):
        raise InputError("command line", "--controllers", f"distinct names from {', '.join(CONTROLLERS)}, "
                         f"got {args.controllers!r}")
    if isinstance(args.animate, str) and args.animate not in names:
        raise InputError("command line", "--animate", f"one of the controllers rehearsed ({', '.join(names)}), "
                         f"got {args.animate!r}")
    if args.jobs is not None:
        check_jobs(args.jobs)
    faults_given = [parse_fault(spec, ("command line", f"--fault {spec}")) for spec in args.fault]
    campaign = _load_campaign(args.campaign)
    _output_folder(args.output)
    refuse_inputs([args.output / e for e in output_entries(names)], _campaign_inputs(campaign), ("command line", "-o"))
    for name in [*names, "check"]:
        _check_output_dir(args.output / name / "metrics.json")
    reference = build_reference(campaign, args.retime)
    check_fault_windows(faults_given, reference, "command line")
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    # no more processes than parts of the work: the controllers, and the outputs (check/, each
    # controller's folder and GIF, the comparison)
    gifs = len(names) if args.animate is True else 1 if args.animate else 0
    jobs = min(jobs, len(names) + 2 + gifs)
    with StagedFolder(args.output, stale=output_entries(names)) as out:   # the lock, then the work
        # the processes the controllers and then the outputs run in, started while the check runs
        # here, and stopped before the outputs are swapped in (no helper thread of theirs alive then)
        # one controller: its loop runs here, on the critical path as the check is, so the workers
        # (warming up, then writing check/) run nicer; several: the loops are theirs
        niceness = WORKER_NICENESS if len(names) == 1 else 0
        with Workers(jobs, niceness) if jobs > 1 else nullcontext() as workers:
            with Progress("check", quiet=args.quiet) as bar:
                bar.stage(0, 1, "the plan and the tensions")
                feasibility = check_any(campaign, jumped_reference(reference, (*campaign.faults, *faults_given)))
            print(f"check: {verdict_of_check(feasibility, campaign)}")
            # check/ is written in the workers while the loops run: one controller's loop runs here
            # (rehearse()) and the workers are idle; with more, it is queued ahead of their loops, and the
            # first worker writes it while the other starts the first loop
            early = start_check_report(out, feasibility, campaign, workers) if workers is not None else None
            rehearsal = rehearse(campaign, names, faults_given, reference=reference, feasibility=feasibility,
                                 progress=not args.quiet, preset=args.preset, jobs=jobs, workers=workers)
            with Progress("outputs", quiet=args.quiet) as bar:
                frames = rehearsal.write_staged(out, animate=args.animate, progress=bar.stage, jobs=jobs,
                                                workers=workers, check_written=early)
        out.commit()
    for name, metrics in rehearsal.metrics.items():
        print(summarise_rehearsal(metrics, args.output / name, name))
        for f in metrics.faults:
            rec = "not within the run" if f.recovery_time_s is None else f"{f.recovery_time_s:.2f} s"
            print(f"  fault {f.name} {f.start_s:g}-{f.end_s:g} s: {f.what_happened}; worst margin "
                  f"{f.worst_margin_mm:.1f} mm over the run ({f.negative_margin_samples} negative samples); "
                  f"error during {f.tracking_error_during_mm:.3f} mm; recovery {rec}")
        stop = metrics.protective_stop
        if stop:
            print(f"  PROTECTIVE STOP at {stop.t_s:.2f} s: {stop.reason}; at rest at "
                  f"{stop.at_rest_t_s:.2f} s, min margin through the braking "
                  f"{stop.min_margin_through_braking_mm:.1f} mm")
    print(f"comparison: {args.output / 'comparison.md'}, {args.output / 'report.html'}")
    for name, count in frames.items():
        print(f"animation: {args.output / name / 'topview.gif'} ({count} frames)")
    if not rehearsal.passed:
        why = [f"protective stop in {', '.join(rehearsal.stopped)}"] if rehearsal.stopped else []
        why += [] if rehearsal.feasibility.feasible else ["the campaign is NOT FEASIBLE"]
        print(f"FAILED: {'; '.join(why)}")
        return EXIT_FAILED_CHECK
    return EXIT_OK


def summarise_rehearsal(metrics: Metrics, out_dir: Path, name: str = "mpc") -> str:
    """One line: steps, wall time, worst tracking errors, worst margin, solver use."""
    from gravcomp.mpc.metrics import TRACKING_TRADE_MM

    err = metrics.tracking_error_mm
    ex = max(v.max for k, v in err.items() if k.startswith("xc"))
    ez = max(v.max for k, v in err.items() if k.startswith("zc"))
    eff, bal, s = metrics.margin_efficiency, metrics.balance_mm, metrics.solver
    traded = f" TRACKING ABOVE {TRACKING_TRADE_MM:g} MM (see report.md);" if metrics.tracking_traded else ""
    return (f"rehearsal {name} ({metrics.preset}): {metrics.steps} steps in "
            f"{metrics.wall_time_s:.1f} s;{traded} "
            f"max tracking error x {ex:.4f} mm, z {ez:.4f} mm; min margin "
            f"{metrics.worst_margin_mm:.1f} mm, {metrics.negative_margin_samples} negative samples, "
            f"margin efficiency min {eff.min:.3f} (>= 0.95 in {100 * eff.share_95:.1f} %); balance max "
            + (", ".join(f"{name} {v.max:.0f} mm" for name, v in bal.items()) or "none (two units)") + "; "
            f"fast path {100 * s.fast_path_share:.0f} %, {s.fallbacks} fallbacks, "
            f"{s.safety_corrections} safety corrections; step p50 {metrics.step_time_ms.p50:.3f} ms "
            f"-> {out_dir}")


def _cmd_sweep(args: argparse.Namespace) -> int:
    import os

    from gravcomp.mpc.rehearsal import CONTROLLERS
    from gravcomp.mpc.sweep import SweepSpec, inputs_sha256, make_engine, run_sweep, write_report
    from gravcomp.mpc.sweep_space import default_vary, parse_vary
    from gravcomp.pipeline.errors import InputError
    from gravcomp.pipeline.progress import Progress

    names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
    if not names or any(n not in CONTROLLERS for n in names) or len(set(names)) != len(names):
        raise InputError("command line", "--controllers", f"distinct names from {', '.join(CONTROLLERS)}, "
                         f"got {args.controllers!r}")
    window = None
    if args.window is not None:
        start, _, end = args.window.partition(":")
        try:
            window = (float(start), float(end))
        except ValueError:
            raise InputError("command line", "--window", f"START_S:END_S, got {args.window!r}") from None
    campaign = _load_campaign(args.campaign)
    vary = tuple(parse_vary(v) for v in args.vary) or default_vary()
    spec = SweepSpec(runs=args.runs, seed=args.seed, vary=vary, window_s=window, controllers=names,
                     design=args.design, campaign_sha256=inputs_sha256(campaign))
    _output_folder(args.output)
    _check_outputs([args.output / n for n in ("runs.csv", "sweep-spec.json", "report.md", "report.html", "sweep.json",
                                              "worst_margin.png")], _campaign_inputs(campaign))
    engine = make_engine(args.engine, os.cpu_count() or 1 if args.jobs is None else args.jobs)
    bar = Progress("sweep", quiet=args.quiet)
    try:
        result = run_sweep(campaign, spec, args.output, engine, progress=bar)
    finally:
        bar.close()
    write_report(result, args.output)
    print(f"sweep: {spec.runs} runs ({result.skipped} done earlier, {result.ran_now} now) of "
          f"{', '.join(names)}; {result.negative_runs} runs with a negative true margin, {result.stopped_runs} "
          f"ended by a protective stop -> {args.output / 'runs.csv'}, {args.output / 'report.md'}")
    return EXIT_FAILED_CHECK if result.negative_runs else EXIT_OK
