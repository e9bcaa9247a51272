"""A whole campaign's rehearsal, as the library runs it: the check, every controller on its own
plant under the supervisor, their metrics and the comparison; written all together or not at all.

``rehearse(campaign)`` is what ``gravcomp rehearse`` runs; :meth:`Rehearsal.write` writes the files
the command writes (``check/``, one folder per controller, the comparison, ``report.html``). With
``jobs`` > 1 both work side by side in spawned processes (the command: the cores), with the same
results; the sweeps' workers run each rehearsal in one process.
Controllers are the shipped ones by name (:data:`gravcomp.mpc.rehearsal.CONTROLLERS`) or any
objects with ``reset`` and ``step`` (:class:`gravcomp.mpc.interface.Controller`), by name.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar, cast

from gravcomp.mpc.interface import Controller
from gravcomp.mpc.metrics import Metrics
from gravcomp.mpc.rehearsal import (
    CONTROLLERS,
    ControllerRun,
    PlantFactory,
    make_controller,
    rehearse_controller,
    simulated_plant,
)
from gravcomp.mpc.workers import Workers
from gravcomp.pipeline.campaign import Campaign, Fault, parse_fault
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.feasibility import Check, Feasibility, check_campaign, check_campaign_units
from gravcomp.pipeline.files import StagedFolder
from gravcomp.pipeline.reference import Reference, build_reference, check_reference

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A controller's name: it names its output folder."""

COMPARISON_ENTRIES: tuple[str, ...] = ("comparison.json", "comparison.md", "report.html", "topview.gif")
"""The files beside the controllers' folders (with the comparison figures)."""


def output_entries(names: Sequence[str] = CONTROLLERS) -> tuple[str, ...]:
    """Everything a rehearsal writes directly in its folder (the shipped controllers' folders
    always among them, so that an earlier run's are replaced too)."""
    from gravcomp.mpc.comparison import FIGURES

    return tuple(dict.fromkeys(("check", *CONTROLLERS, *names, *COMPARISON_ENTRIES, *FIGURES)))


def _reserved() -> tuple[str, ...]:
    """Names a controller cannot have: the check's folder and the comparison's files."""
    from gravcomp.mpc.comparison import FIGURES

    return ("check", *COMPARISON_ENTRIES, *FIGURES)


def check_fault_windows(faults: Sequence[Fault], reference: Reference, where: str | Path) -> None:
    """Every fault's window starts within the campaign (0 to its last sample), else InputError at
    ``where``."""
    end = float(reference.t_s[-1])
    for f in faults:
        if f.start_s > end:
            raise InputError(where, f"fault {f.name}", f"a window that starts within the campaign (0 to {end:g} s), "
                             f"got {f.start_s:g} s")


@dataclass(frozen=True)
class Rehearsal:
    """A finished rehearsal of a campaign.

    Attributes:
        campaign, reference (with any ``reference-jump`` applied), feasibility: what was rehearsed.
        faults: every fault injected (the campaign's, then those given).
        verdict: the check's verdict (the first line of its report).
        runs: name → :class:`gravcomp.mpc.rehearsal.ControllerRun`, in the order given; each
            run's ``metrics`` is its ``metrics.json`` content.
    """

    campaign: Campaign
    reference: Reference
    feasibility: Check
    faults: tuple[Fault, ...]
    verdict: str
    runs: dict[str, ControllerRun]

    @property
    def metrics(self) -> dict[str, Metrics]:
        """name → the run's metrics (``metrics.json``)."""
        return {name: run.metrics for name, run in self.runs.items()}

    @property
    def stopped(self) -> list[str]:
        """The controllers whose run ended in a protective stop."""
        return [name for name, run in self.runs.items() if run.metrics.protective_stop is not None]

    @property
    def passed(self) -> bool:
        """The campaign is collision-feasible and no run ended in a protective stop (the cables'
        tension windows are the check's verdict, in its report, not the rehearsal's)."""
        return self.feasibility.feasible and not self.stopped

    def write(self, out_dir: str | Path, animate: bool | str | Sequence[str] = False,
              progress: Callable[[int, int, str], None] | None = None, jobs: int = 1,
              workers: Workers | None = None) -> Path:
        """Write every output into ``out_dir`` (created if needed), replacing an earlier run's all
        together or not at all (other files there are kept); return ``out_dir``. ``animate``,
        ``progress``, ``jobs``, ``workers``: :meth:`write_staged`."""
        out = Path(out_dir)
        with StagedFolder(out, stale=output_entries(list(self.runs))) as staged:
            self.write_staged(staged, animate, progress, jobs, workers)
            staged.commit()
        return out

    def animated(self, animate: bool | str | Sequence[str]) -> list[str]:
        """The controllers ``animate`` asks for: True every one, a name or names those (each must
        have run), False none.

        Raises:
            InputError: a name that is not one of the rehearsal's controllers.
        """
        if animate is True:
            return list(self.runs)
        if not animate:
            return []
        names = [animate] if isinstance(animate, str) else list(animate)
        unknown = [n for n in names if n not in self.runs]
        if unknown:
            raise InputError("Rehearsal.write", "animate", f"one of the controllers rehearsed "
                             f"({', '.join(self.runs)}), got {', '.join(unknown)}")
        return names

    def write_staged(self, staged: StagedFolder, animate: bool | str | Sequence[str] = False,
                     progress: Callable[[int, int, str], None] | None = None, jobs: int = 1,
                     workers: Workers | None = None, check_written: Future[object] | None = None) -> dict[str, int]:
        """Write every output into an open :class:`gravcomp.pipeline.files.StagedFolder` (its
        caller commits it): ``check/``, ``<name>/`` per controller, the comparison beside them,
        ``<name>/topview.gif`` for each controller ``animate`` names (:meth:`animated`), then
        ``report.html`` (:mod:`gravcomp.mpc.report`, which embeds them all); return each GIF's frame
        count by controller. ``progress(done, total, what)`` is told each part before it is written
        (with ``jobs`` > 1, as it is finished). ``jobs`` > 1: the parts before ``report.html`` are
        written side by side in that many spawned processes (the same files; never inside a process
        that cannot have children, such as a Dask worker), or in ``workers``
        (:class:`gravcomp.mpc.workers.Workers`, already started: ``jobs`` is then theirs).
        ``check_written``: ``check/`` is being written already (:func:`start_check_report`), and is
        waited for here (its error raised)."""
        from gravcomp._version import __version__
        from gravcomp.mpc.comparison import GIF_FRAMES, write_comparison
        from gravcomp.mpc.comparison import animate as animate_run
        from gravcomp.mpc.outputs import write_rehearsal
        from gravcomp.mpc.report import noise_floor_mm, rehearsal_report
        from gravcomp.pipeline.files import write_outputs

        names = list(self.runs)
        gifs = self.animated(animate)
        if check_written is not None and check_written.done():
            check_written.result()               # check/ failed already: nothing more is written
        for name in names if check_written is not None else [*names, "check"]:
            staged.path(name).mkdir()
        check: list[tuple[str, Callable[..., object], tuple[object, ...]]] = [] if check_written is not None else [
            ("check/", _check_report(self.feasibility), (self.feasibility, self.campaign, staged.path("check")))]
        jobs = jobs if workers is None else workers.jobs
        apart = jobs > 1        # side by side: each run's figures apart from its texts, the figures first
        runs: list[tuple[str, Callable[..., object], tuple[object, ...]]] = [
            (f"{name}/ (figures)" if apart else f"{name}/ (log.csv, figures)", write_rehearsal,
             (run, staged.path(name), self.verdict, not apart, True)) for name, run in self.runs.items()]
        texts: list[tuple[str, Callable[..., object], tuple[object, ...]]] = [
            (f"{name}/ (log.csv)", write_rehearsal, (run, staged.path(name), self.verdict, True, False))
            for name, run in self.runs.items()] if apart else []
        comparison: tuple[str, Callable[..., object], tuple[object, ...]] = (
            "the comparison", write_comparison, (self.runs, self.metrics, staged.path(""), self.verdict,
                                                 noise_floor_mm(self.campaign)))
        parts: list[tuple[str, Callable[..., object], tuple[object, ...]]] = [
            *([*runs, comparison, *check, *texts] if apart else [*check, *runs, comparison]),
            *((f"{name}/topview.gif", animate_run, (self.runs[name], self.feasibility.f_m,
                                                    staged.path(name) / "topview.gif",
                                                    GIF_FRAMES, self.campaign.rig.slider_travel_m))
              for name in gifs)]
        total = len(parts) + 1
        tell = progress or (lambda done, total, what: None)
        if jobs > 1 and len(parts) > 1:
            results = _in_workers(workers, jobs, [(function, args) for _, function, args in parts],
                                  lambda i, finished: tell(finished, total, f"{parts[i][0]} written"))
        else:
            results = []
            for i, (what, function, args) in enumerate(parts):
                tell(i, total, what)
                results.append(function(*args))
        frames = {name: cast(int, results[len(parts) - len(gifs) + i]) for i, name in enumerate(gifs)}
        if check_written is not None:
            check_written.result()
        tell(total - 1, total, "report.html")
        page = rehearsal_report(self.campaign, self.feasibility, self.verdict, self.runs, self.metrics,
                                staged.path(""), self.faults, __version__)
        write_outputs(staged.path(""), {"report.html": page}, {})
        return frames


def _check_report(check: Check) -> Callable[[Check, Campaign, Path], object]:
    """The writer of ``check/``: the three units' report or the N-unit one."""
    from gravcomp.pipeline.feasibility_report import write_report
    from gravcomp.pipeline.units_report import write_units_report

    return cast(Callable[[Check, Campaign, Path], object],
                write_report if isinstance(check, Feasibility) else write_units_report)


def start_check_report(staged: StagedFolder, check: Check, campaign: Campaign, workers: Workers) -> Future[object]:
    """``check/`` of a rehearsal written now in ``workers``, into ``staged`` (the check's report:
    it needs no run; :meth:`Rehearsal.write_staged` waits for it with ``check_written``).
    ``gravcomp rehearse`` starts it as the check is done: with one controller its loop runs in this
    process and the workers would be idle; with several it is queued ahead of their loops."""
    staged.path("check").mkdir()
    return workers.submit(_check_report(check), check, campaign, staged.path("check"))


def check_any(campaign: Campaign, reference: Reference) -> Check:
    """The check of a campaign's reference: :func:`gravcomp.pipeline.feasibility.check_campaign`
    for the paper's three units (1, 3, 5), :func:`gravcomp.pipeline.feasibility.check_campaign_units` (the
    per-sample best and the plan) for any other units."""
    from gravcomp.pipeline.axes import THREE_UNITS

    if campaign.layout == THREE_UNITS:
        return check_campaign(campaign, reference)
    return check_campaign_units(campaign, reference)


def verdict_of_check(check: Check, campaign: Campaign) -> str:
    """The check's verdict (the first line of its report)."""
    from gravcomp.pipeline.feasibility_report import verdict_of
    from gravcomp.pipeline.units_report import units_verdict

    return verdict_of(check, campaign) if isinstance(check, Feasibility) else units_verdict(check)


def _names(controllers: Sequence[str]) -> list[str]:
    """The shipped controllers' names, distinct and known (:data:`CONTROLLERS`), else InputError."""
    names = list(controllers)
    if len(set(names)) != len(names):
        raise InputError("controllers", "", f"distinct names, got {', '.join(names)}")
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise InputError("controllers", unknown[0], f"one of {', '.join(CONTROLLERS)}")
    return names


def _controllers(controllers: Sequence[str] | Mapping[str, Controller], campaign: Campaign, reference: Reference,
                 feasibility: Check, preset: str | None) -> dict[str, Controller]:
    if isinstance(controllers, str):
        raise InputError("controllers", "", "a sequence of names or a mapping name → controller, got a string")
    if isinstance(controllers, Mapping):
        given = dict(controllers)
    else:
        given = {n: make_controller(n, campaign, reference, feasibility, preset) for n in _names(controllers)}
    if not given:
        raise InputError("controllers", "", "at least one controller")
    for name, controller in given.items():
        if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or name in _reserved():
            raise InputError("controllers", repr(name), "a name of letters, digits, '_', '-' or '.' (it names a "
                             "folder) other than 'check' and the comparison's files")
        if not isinstance(controller, Controller):
            raise InputError("controllers", name, f"an object with reset(positions_m) and step(measurement), got "
                             f"{type(controller).__name__}")
    return given


def _rehearse_named(name: str, campaign: Campaign, reference: Reference, feasibility: Check,
                    faults: tuple[Fault, ...], preset: str | None) -> ControllerRun:
    """A shipped controller built and rehearsed in this process (a worker of :func:`rehearse`'s
    pool: the controller is made here, from its name, not sent; its run is sent back)."""
    controller = make_controller(name, campaign, reference, feasibility, preset)
    return rehearse_controller(name, controller, campaign, reference, feasibility, faults)


R = TypeVar("R")


def _in_workers(workers: Workers | None, jobs: int, work: Sequence[tuple[Callable[..., R], tuple[object, ...]]],
                done: Callable[[int, int], None] | None = None) -> list[R]:
    """``work`` run by :meth:`Workers.run` in ``workers``, or in ``jobs`` processes started for it."""
    if workers is not None:
        return workers.run(work, done)
    with Workers(min(jobs, len(work))) as started:
        return started.run(work, done)


def rehearse(campaign: Campaign, controllers: Sequence[str] | Mapping[str, Controller] = CONTROLLERS,
             faults: Sequence[Fault | str] = (), reference: Reference | None = None,
             feasibility: Check | None = None, plant: PlantFactory | None = None,
             progress: bool | Callable[[str], Callable[[int, int], None]] = False,
             preset: str | None = None, retime: str | None = None, jobs: int = 1,
             workers: Workers | None = None) -> Rehearsal:
    """Rehearse a campaign: the check, then every controller closed-loop on its own plant under
    the supervisor, over the whole reference.

    Args:
        campaign: from :func:`gravcomp.pipeline.campaign.load_campaign`.
        controllers: names of shipped controllers (:data:`gravcomp.mpc.rehearsal.CONTROLLERS`), or
            a mapping name → any object with ``reset(positions_m)`` and ``step(measurement) ->
            command`` (each name becomes an output folder).
        faults: injected in addition to the campaign's ``[[faults]]``: :class:`Fault` or
            ``NAME[@START_S[:END_S]]`` (:func:`gravcomp.pipeline.campaign.parse_fault`).
        reference: the reference to rehearse (default: built from the campaign, timing
            ``retime`` or the campaign's). ``reference-jump`` faults are applied to it.
        feasibility: its check, of the reference with the ``reference-jump`` faults applied
            (default: :func:`check_any` of that).
        plant: makes each controller its own plant, ``plant(campaign, initial_positions_m)``
            (default: the simulated rig of the campaign's ``[plant]``).
        progress: True draws a progress bar per controller on stderr (when it is a terminal); a
            callable ``progress(label)`` returns a ``(done, total)`` callback instead.
        preset: the MPC's preset (default: the campaign's).
        jobs: with more than one, and shipped controllers by name on the default plant, the
            controllers run side by side in ``jobs`` spawned processes, each built in its own
            (the same runs as one by one: the same seeds and sums; only the wall and step times
            differ). Never inside a process that cannot have children (a Dask worker is a daemon):
            the sweeps run each rehearsal with one. A progress bar then counts the controllers.
        workers: already started processes (:class:`gravcomp.mpc.workers.Workers`) to run the
            controllers in instead (``jobs`` is then theirs); the outputs can reuse them.

    Raises:
        InputError: a controller name or object that cannot be rehearsed, a fault window beyond
            the campaign, or any invalid setting (before any controller runs; with ``jobs`` > 1 a
            controller's own settings are checked as it is built, in its process, and nothing is
            returned).
    """
    from gravcomp.mpc.faults import jumped_reference
    from gravcomp.mpc.outputs import completed_metrics
    from gravcomp.pipeline.progress import Progress

    given = tuple(parse_fault(f) if isinstance(f, str) else f for f in faults)
    every_fault = (*campaign.faults, *given)
    if reference is None:
        reference = build_reference(campaign, retime)
    check_reference(reference, campaign, "reference")
    check_fault_windows(campaign.faults, reference, campaign.path)
    check_fault_windows(given, reference, "faults")
    reference = jumped_reference(reference, every_fault)
    if feasibility is None:
        feasibility = check_any(campaign, reference)
    verdict = verdict_of_check(feasibility, campaign)
    bars: Callable[[str], Callable[[int, int], None]] | None
    bars = Progress if progress is True else (progress or None)
    done: dict[str, ControllerRun] = {}
    jobs = jobs if workers is None else workers.jobs
    if jobs > 1 and plant is None and not isinstance(controllers, (str, Mapping)) and len(controllers) > 1:
        names = _names(controllers)      # each built in its own process
        bar = bars(f"rehearse {', '.join(names)}") if bars is not None else None
        work = [(_rehearse_named, (n, campaign, reference, feasibility, every_fault, preset)) for n in names]
        with bar if isinstance(bar, Progress) else nullcontext():
            tick = None if bar is None else (lambda i, finished, show=bar: show(finished, len(names)))
            done = dict(zip(names, _in_workers(workers, jobs, work, tick), strict=True))
    else:
        for name, controller in _controllers(controllers, campaign, reference, feasibility, preset).items():
            bar = bars(f"rehearse {name}") if bars is not None else None
            with bar if isinstance(bar, Progress) else nullcontext():
                done[name] = rehearse_controller(name, controller, campaign, reference, feasibility, every_fault,
                                                 progress=bar, plant=plant or simulated_plant)
    runs = {name: dataclasses.replace(run, metrics=completed_metrics(run.metrics, feasibility))
            for name, run in done.items()}
    return Rehearsal(campaign=campaign, reference=reference, feasibility=feasibility, faults=every_fault,
                     verdict=verdict, runs=runs)
