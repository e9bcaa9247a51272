"""The ``gravcomp`` command.

``build_parser()`` builds the argument parser; ``main(argv=None) -> int`` runs one command and
returns its exit code: 0 success, 1 a check that did not pass, 2 bad input (one line on stderr
naming the file and the row, column or key, no traceback, nothing written). ``--debug`` shows the
traceback. Heavy imports (Pinocchio, toppra, Clarabel, matplotlib) happen inside the commands.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED_CHECK = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse with our one-line error format and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"gravcomp: error: command line: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``gravcomp`` argument parser with all its subcommands."""
    parser = _Parser(prog="gravcomp", description="Ground-test toolkit for a multi-point "
                     "suspension gravity-compensation rig: reference, feasibility, rehearsal.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    ref = sub.add_parser("reference", help="keyframes → suspension-interface reference CSV")
    ref.add_argument("campaign", nargs="?", type=Path,
                     help="campaign TOML (default: the embedded Table 2 campaign)")
    ref.add_argument("-o", "--output", type=Path, default=Path("gravcomp-out/reference.csv"),
                     help="reference CSV to write (default: %(default)s); a .meta.json goes beside it")
    ref.add_argument("--retime", choices=("keyframes", "toppra"),
                     help="timing mode (default: the campaign's timing.mode)")
    ref.set_defaults(func=_cmd_reference)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gravcomp`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    from pipeline.errors import GravcompError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except GravcompError as exc:
        if args.debug:
            raise
        print(f"gravcomp: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("gravcomp: interrupted; nothing written", file=sys.stderr)
        return 130


def _load_campaign(path: Path | None):
    from pipeline.campaign import default_campaign_path, load_campaign

    return load_campaign(path if path is not None else default_campaign_path())


def _prepare_output_dir(path: Path) -> None:
    """Create the directory that will hold ``path``; an unwritable place is bad input."""
    from pipeline.errors import InputError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path, "", f"cannot create its directory ({exc.strerror})") from None


def _cmd_reference(args: argparse.Namespace) -> int:
    from cli.progress import Progress
    from pipeline.reference import build_reference, reference_meta, write_reference

    campaign = _load_campaign(args.campaign)
    _prepare_output_dir(args.output)
    bar = Progress("reference")
    try:
        reference = build_reference(campaign, args.retime, progress=bar)
    finally:
        bar.close()
    write_reference(reference, args.output, reference_meta(reference, campaign))
    print(summarise_reference(reference, args.output))
    return EXIT_OK


def summarise_reference(reference, path: Path) -> str:
    """One line: duration, samples, workspace of each interface [mm], peak interface speed."""
    import numpy as np

    from pipeline.campaign import UNITS

    parts = []
    for i, unit in enumerate(UNITS):
        x, z = reference.position[:, i, 0] * 1e3, reference.position[:, i, 2] * 1e3
        parts.append(f"sp{unit} x [{x.min():.0f}, {x.max():.0f}] z [{z.min():.0f}, {z.max():.0f}]")
    speed = np.linalg.norm(reference.velocity[:, :, [0, 2]], axis=2)
    k, i = np.unravel_index(np.argmax(speed), speed.shape)
    return (f"reference ({reference.mode}): {reference.duration_s:.2f} s, {reference.samples} samples; "
            f"workspace mm: {'; '.join(parts)}; peak interface speed {1e3 * speed[k, i]:.0f} mm/s "
            f"(sp{UNITS[i]} at {reference.t_s[k]:.2f} s) -> {path}")
