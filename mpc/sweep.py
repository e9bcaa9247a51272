"""Monte-Carlo sweeps of the rehearsal over the rig's imperfections: one design, many runs, any engine.

A sweep samples the simulated plant's parameters over a box by a scrambled space-filling design
(:mod:`scipy.stats.qmc`: Latin hypercube or Sobol), runs one closed-loop rehearsal per sample
(the reference and the check with its plan are computed once per sweep), and streams one row per
run and controller to ``runs.csv`` as runs finish. A rerun with the same arguments into the same
folder skips the rows already there (a killed sweep loses at most the runs in flight; each row is
written whole, flushed and synced). The report (``report.md``, ``report.html``, ``sweep.json``, a
figure of the worst margin against each varied parameter) is written at the end, all together.

Parameters (``--vary NAME=LO:HI``; every value in SI units), with the nominal box of a realistic rig
as the default range (:data:`gravcomp.mpc.sweep_space.PARAMETERS`):

- ``delay_s``: the plant's transport delay [s];
- ``servo_lag_s``: the axes' first-order servo lag [s];
- ``gain``: the per-axis gain on commanded increments [-]; the design samples the box's half-width
  ``e`` about 1 as ``|g − 1|`` and each axis draws its own gain in ``[1 − e, 1 + e]`` from the run's
  seed;
- ``noise_std_m``: measurement noise [m]; ``encoder_resolution_m``: quantisation [m];
- the arm as the rig sees it (:mod:`gravcomp.mpc.arm`, the campaign's ``[arm]``):
  ``arm_speed_error`` [-] and ``arm_start_delay_s`` [s] (signed ranges: the arm early or late,
  fast or slow), ``arm_path_offset_m`` (the offset's size [m]; its direction in x–z is drawn from
  the run's seed), ``measurement_noise_m`` [m] and ``measurement_latency_s`` [s] of the interfaces'
  measurement. The reference and the plan stay the sweep's: the arm's deviations change the arm,
  not the plan.

Engines, behind one interface (:class:`Engine`): ``local`` (a process pool, ``jobs`` workers) and
Dask (``distributed``: a ``LocalCluster`` of ``jobs`` single-threaded worker processes, or an
existing scheduler by address). The same seeds give the same rows whichever engine runs them.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gravcomp.mpc.sweep_space import ARM_KEYS, PARAMETERS
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.errors import InputError

if TYPE_CHECKING:
    from concurrent.futures import ProcessPoolExecutor

DESIGNS: tuple[str, ...] = ("lhs", "sobol")
"""Space-filling designs: scrambled Latin hypercube (any number of runs) or scrambled Sobol."""


SEED_STRIDE = 1_000_003
"""Run r of a sweep with seed S seeds its plant with ``S · SEED_STRIDE + r``."""


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs (validated on construction; ``sweep-spec.json`` in its folder).

    Attributes:
        runs: number of runs. seed: the design's and the plants' seed. vary: ``(name, low, high)``
            per varied parameter (SI units). window_s: ``(start, end)`` of the campaign rehearsed
            [s] (None: all of it). controllers: shipped controller names. design: ``lhs`` or
            ``sobol``. campaign_sha256: one hash of the campaign file, its URDF and keyframes
            (:func:`inputs_sha256`; a rerun must match it).
    """

    runs: int
    seed: int
    vary: tuple[tuple[str, float, float], ...]
    window_s: tuple[float, float] | None
    controllers: tuple[str, ...]
    design: str = "lhs"
    campaign_sha256: str = ""

    def __post_init__(self) -> None:
        if not 1 <= self.runs <= 100_000:
            raise InputError("sweep", "--runs", f"a number of runs in [1, 100000], got {self.runs}")
        if not 0 <= self.seed < 2**32:
            raise InputError("sweep", "--seed", f"a seed in [0, 2^32), got {self.seed}")
        if self.design not in DESIGNS:
            raise InputError("sweep", "--design", f"one of {', '.join(DESIGNS)}, got {self.design!r}")
        names = [v[0] for v in self.vary]
        for name, low, high in self.vary:
            if name not in PARAMETERS:
                raise InputError("sweep", f"--vary {name}", f"one of {', '.join(PARAMETERS)}")
            signed = PARAMETERS[name].signed
            if not (math.isfinite(low) and math.isfinite(high) and (signed or low >= 0) and low <= high):
                least = "" if signed else "0 ≤ "
                raise InputError("sweep", f"--vary {name}", f"a range {least}LO ≤ HI, got {low}:{high}")
        if len(set(names)) != len(names) or not names:
            raise InputError("sweep", "--vary", f"distinct parameters, at least one, got {', '.join(names) or 'none'}")
        if self.window_s is not None and not 0 <= self.window_s[0] < self.window_s[1]:
            raise InputError("sweep", "--window", f"START_S:END_S with 0 ≤ start < end, got {self.window_s}")

    def to_dict(self) -> dict[str, Any]:
        return {"runs": self.runs, "seed": self.seed, "vary": [list(v) for v in self.vary],
                "window_s": None if self.window_s is None else list(self.window_s),
                "controllers": list(self.controllers), "design": self.design,
                "campaign_sha256": self.campaign_sha256}


def inputs_sha256(campaign: Campaign) -> str:
    """One hash of what the sweep's reference is made of: the campaign file, its URDF and keyframes."""
    import hashlib

    from gravcomp.pipeline.files import sha256_file

    parts = [campaign.sha256, sha256_file(campaign.urdf_path), sha256_file(campaign.keyframes_path)]
    return hashlib.sha256("".join(parts).encode()).hexdigest()


def check_ranges(campaign: Campaign, spec: SweepSpec) -> None:
    """Every varied range within what the plant accepts: both ends applied to the campaign, the
    plant's own validation naming the key (InputError at ``--vary NAME``), before any run."""
    names = tuple(v[0] for v in spec.vary)
    for end in (1, 2):
        for i, name in enumerate(names):
            values = np.array([v[end] if j == i else 0.5 * (v[1] + v[2]) for j, v in enumerate(spec.vary)])
            try:
                run_campaign(campaign, names, values, spec.seed)
            except InputError as exc:
                raise InputError("command line", f"--vary {name}", f"a range the plant accepts ({exc.where}: "
                                 f"{exc.expected})") from None


def design(spec: SweepSpec) -> np.ndarray:
    """(runs, d) the parameter values of every run, in the order of ``spec.vary``: a scrambled
    design on the unit cube, scaled to each range."""
    from scipy.stats import qmc

    d = len(spec.vary)
    sampler = (qmc.LatinHypercube(d, seed=spec.seed) if spec.design == "lhs"
               else qmc.Sobol(d, scramble=True, seed=spec.seed))
    if spec.design == "sobol":
        m = math.ceil(math.log2(spec.runs))
        unit = sampler.random_base2(m)[: spec.runs]
    else:
        unit = sampler.random(spec.runs)
    lo = np.array([v[1] for v in spec.vary])
    hi = np.array([v[2] for v in spec.vary])
    return lo + unit * (hi - lo)


def run_campaign(campaign: Campaign, names: tuple[str, ...], values: np.ndarray, seed: int) -> Campaign:
    """The campaign with one run's plant and arm parameters and seed."""
    plant = campaign.plant
    given = dict(zip(names, map(float, values), strict=True))
    arm: dict[str, Any] = {key: given[name] for name, key in ARM_KEYS.items() if name in given}
    if "arm_path_offset_m" in given:
        angle = np.random.default_rng([seed, 4]).uniform(0.0, 2.0 * np.pi)
        size = given["arm_path_offset_m"]
        arm["path_offset_m"] = (float(size * np.cos(angle)), float(size * np.sin(angle)))
    changes: dict[str, Any] = {"seed": seed}
    for key in ("delay_s", "servo_lag_s", "noise_std_m", "encoder_resolution_m"):
        if key in given:
            changes[key] = given[key]
    if "gain" in given:
        spread = abs(given["gain"] - 1.0)
        rng = np.random.default_rng([seed, 2])
        changes["gain"] = tuple(float(g) for g in 1.0 + rng.uniform(-spread, spread, campaign.layout.n_axes))
    return dataclasses.replace(campaign, plant=dataclasses.replace(plant, **changes),
                               arm=dataclasses.replace(campaign.arm, **arm))


@dataclass(frozen=True)
class SweepTask:
    """One run: its index, parameter values (in the spec's order) and plant seed."""

    run: int
    values: tuple[float, ...]
    seed: int


@dataclass(frozen=True)
class Shared:
    """What every run of a sweep shares: the campaign, the (windowed) reference and its check."""

    campaign: Campaign
    reference: Any
    check: Any
    names: tuple[str, ...]
    controllers: tuple[str, ...]


ROW_FIELDS: tuple[str, ...] = ("run", "controller", "seed", "complete", "worst_margin_mm", "negative_samples",
                               "tracking_max_mm", "tracking_p95_mm", "protective_stop_t_s", "stop_reason",
                               "qp_solves", "fallbacks", "margins_dropped_steps", "correction_yielded_steps",
                               "guard_braked_steps", "safety_corrections", "wall_time_s")
"""The columns of ``runs.csv`` after the varied parameters' (``<name>`` each, SI)."""


def rehearse_task(task: SweepTask, shared: Shared) -> list[dict[str, Any]]:
    """One run: every controller closed-loop on its plant; one row each (module docstring)."""
    from gravcomp.mpc.workflow import rehearse

    campaign = run_campaign(shared.campaign, shared.names, np.array(task.values), task.seed)
    result = rehearse(campaign, list(shared.controllers), reference=shared.reference, feasibility=shared.check)
    rows = []
    for name, run in result.runs.items():
        m = run.metrics
        log = run.log
        C = log.controlled
        err = np.maximum(np.abs(log.error_x[:C]).max(axis=1), np.abs(log.error_z[:C]).max(axis=1)) if C else np.zeros(1)
        stop = m.protective_stop
        rows.append({"run": task.run, "controller": name, "seed": task.seed, "complete": stop is None,
                     **dict(zip(shared.names, task.values, strict=True)),
                     "worst_margin_mm": float(1e3 * log.margins.min()),
                     "negative_samples": m.negative_margin_samples,
                     "tracking_max_mm": float(1e3 * err.max()), "tracking_p95_mm": float(1e3 * np.percentile(err, 95)),
                     "protective_stop_t_s": "" if stop is None else stop.t_s,
                     "stop_reason": "" if stop is None else stop.reason,
                     "qp_solves": m.solver.qp_solves, "fallbacks": m.solver.fallbacks,
                     "margins_dropped_steps": m.solver.margins_dropped_steps,
                     "correction_yielded_steps": m.solver.correction_yielded_steps,
                     "guard_braked_steps": m.solver.guard_braked_steps,
                     "safety_corrections": m.solver.safety_corrections, "wall_time_s": m.wall_time_s})
    return rows


class Engine(Protocol):
    """Runs tasks, yielding each task's rows as it finishes (any order)."""

    def map(self, tasks: list[SweepTask], shared: Shared) -> Iterator[list[dict[str, Any]]]: ...

    def close(self) -> None: ...


_WORKER_SHARED: Shared | None = None


def _init_worker(shared: Shared) -> None:
    global _WORKER_SHARED
    _WORKER_SHARED = shared


def _local_task(task: SweepTask) -> list[dict[str, Any]]:
    if _WORKER_SHARED is None:   # pragma: no cover - the pool's initializer always ran
        raise RuntimeError("the worker was not initialised")
    return rehearse_task(task, _WORKER_SHARED)


class LocalEngine:
    """A process pool of ``jobs`` workers, each given the shared data once."""

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs
        self._pool: ProcessPoolExecutor | None = None

    def map(self, tasks: list[SweepTask], shared: Shared) -> Iterator[list[dict[str, Any]]]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed  # here: every command imports this module

        self._pool = ProcessPoolExecutor(max_workers=self.jobs, initializer=_init_worker, initargs=(shared,),
                                         mp_context=multiprocessing.get_context("spawn"))
        futures = [self._pool.submit(_local_task, t) for t in tasks]
        for future in as_completed(futures):
            yield future.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class DaskEngine:
    """Dask ``distributed``: a ``LocalCluster`` of ``jobs`` single-threaded worker processes, or
    the scheduler at ``address`` (``tcp://HOST:PORT``)."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("command line", "--engine", "the Dask engine needs `distributed` (pip install "
                             "'gravcomp[dask]')") from None
        if address is None:
            import dask

            # no statistical profiler in the workers: it samples the task's stack every 10 ms under the
            # GIL (one worker's full-campaign runs took 7.6–8.0 s with it, 6.5–7.3 s without, in one
            # measurement; bench/sweep.py's noise hides the difference)
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                self._cluster: Any = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                  dashboard_address=None)
            self.client = Client(self._cluster)
        else:
            self._cluster = None
            try:
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise InputError("command line", "--engine", f"a Dask scheduler that answers at {address} "
                                 f"({type(exc).__name__}: {exc})") from None

    def map(self, tasks: list[SweepTask], shared: Shared) -> Iterator[list[dict[str, Any]]]:
        from distributed import as_completed as dask_completed

        held = self.client.scatter(shared, broadcast=True)
        futures = self.client.map(rehearse_task, tasks, shared=held, pure=False)
        for future in dask_completed(futures):
            yield future.result()

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


CONNECT_TIMEOUT_S = 10.0
"""How long a sweep waits for a Dask scheduler given by address [s]."""


JOBS_MAX = 256
"""The most worker processes ``--jobs`` may ask for (``sweep`` and ``rehearse``)."""


def check_jobs(jobs: int) -> int:
    """``jobs``, a number of worker processes in [1, :data:`JOBS_MAX`], else InputError (``--jobs``)."""
    if not 1 <= jobs <= JOBS_MAX:
        raise InputError("command line", "--jobs", f"a number of workers in [1, {JOBS_MAX}], got {jobs}")
    return jobs


def make_engine(engine: str, jobs: int) -> Engine:
    """``local``, ``dask`` (a local cluster) or ``dask://HOST:PORT``."""
    check_jobs(jobs)
    if engine == "local":
        return LocalEngine(jobs)
    if engine == "dask":
        return DaskEngine(jobs)
    if engine.startswith("dask://"):
        return DaskEngine(jobs, "tcp://" + engine.removeprefix("dask://"))
    raise InputError("command line", "--engine", f"local, dask or dask://HOST:PORT, got {engine!r}")


# --------------------------------------------------------------------------- the folder


SPEC_FILE = "sweep-spec.json"
RUNS_FILE = "runs.csv"


def columns(spec: SweepSpec) -> list[str]:
    """``runs.csv``'s header: run, controller, seed, complete, the varied parameters, the results."""
    return [*ROW_FIELDS[:4], *(v[0] for v in spec.vary), *ROW_FIELDS[4:]]


def finished_rows(out_dir: Path, spec: SweepSpec) -> list[dict[str, str]]:
    """The rows of an earlier run of the same sweep in ``out_dir`` (none when there is none);
    InputError when the folder holds a sweep with other arguments."""
    spec_path, runs_path = out_dir / SPEC_FILE, out_dir / RUNS_FILE
    if not spec_path.exists():
        return []
    try:
        earlier = json.loads(spec_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(spec_path, "", f"a sweep's arguments ({exc})") from None
    if earlier != spec.to_dict():
        raise InputError(out_dir, SPEC_FILE, "the same sweep's arguments to resume (another sweep was run into "
                         "this folder: choose another -o)")
    if not runs_path.exists():
        return []
    text = runs_path.read_text()
    lines = text.splitlines(keepends=True)
    whole = [line for line in lines if line.endswith("\n")]   # a row cut short by a kill is dropped
    reader = csv.DictReader(io.StringIO("".join(whole)))
    if reader.fieldnames != columns(spec):
        raise InputError(runs_path, "header", f"the columns {', '.join(columns(spec))}")
    return list(reader)


def _append(handle: io.TextIOBase, header: list[str], row: dict[str, Any]) -> None:
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=header, lineterminator="\n").writerow(
        {k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
    handle.write(buf.getvalue())
    handle.flush()
    os.fsync(handle.fileno())


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: its spec, every row (as strings, as in ``runs.csv``), and how many runs ran now."""

    spec: SweepSpec
    rows: list[dict[str, str]]
    ran_now: int
    skipped: int

    @property
    def negative_rows(self) -> int:
        """Rows (a run's controller) with a negative true margin."""
        return sum(int(r["negative_samples"]) > 0 for r in self.rows)

    @property
    def stopped_rows(self) -> list[dict[str, str]]:
        """Rows (a run's controller) ended by a protective stop."""
        return [r for r in self.rows if r["complete"] != "True"]

    @property
    def negative_runs(self) -> int:
        """Runs in which some controller had a negative true margin."""
        return len({r["run"] for r in self.rows if int(r["negative_samples"]) > 0})

    @property
    def stopped_runs(self) -> int:
        """Runs in which some controller was stopped."""
        return len({r["run"] for r in self.stopped_rows})


def run_sweep(campaign: Campaign, spec: SweepSpec, out_dir: Path, engine: Engine,
              progress: Callable[[int, int, str], None] | None = None) -> SweepResult:
    """Run the sweep's missing runs into ``out_dir`` (module docstring) and return every row;
    ``progress(done, total, note)`` after each run, the note counting the runs stopped and those
    with a negative margin so far, and the time left at the pace so far. Everything that can
    refuse the sweep (the ranges against the plant, the window, the campaign's faults, another
    sweep's arguments or lock) is checked before anything is written."""
    from gravcomp.mpc.faults import jumped_reference
    from gravcomp.mpc.workflow import check_any, check_fault_windows
    from gravcomp.pipeline.files import atomic_write_text
    from gravcomp.pipeline.reference import build_reference

    done = finished_rows(out_dir, spec) if out_dir.is_dir() else []
    controllers_of: dict[str, set[str]] = {}
    for r in done:                                 # a run counts when every controller's row is there
        controllers_of.setdefault(r["run"], set()).add(r["controller"])
    complete_runs = {int(run) for run, names in controllers_of.items() if names == set(spec.controllers)}
    done = [r for r in done if int(r["run"]) in complete_runs]
    check_ranges(campaign, spec)
    reference = build_reference(campaign)
    if spec.window_s is not None:
        reference = window(reference, *spec.window_s)
    check_fault_windows(campaign.faults, reference, campaign.path)
    # the check of the reference with the campaign's jumps, as the rehearsal checks it; each run's
    # rehearsal applies them to the reference itself (handed the jumped one, it jumped it twice)
    check = check_any(campaign, jumped_reference(reference, campaign.faults))
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock(out_dir)
    try:
        atomic_write_text(out_dir / SPEC_FILE, json.dumps(spec.to_dict(), indent=1) + "\n")
        header = columns(spec)
        runs_path = out_dir / RUNS_FILE
        # the table anew: the whole rows of an earlier run (a row a kill cut short is dropped)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
        writer.writeheader()
        writer.writerows(done)
        atomic_write_text(runs_path, buf.getvalue())
        names = tuple(v[0] for v in spec.vary)
        tasks = [t for t in tasks_of(spec) if t.run not in complete_runs]
        shared = Shared(campaign, reference, check, names, spec.controllers)
        rows: list[dict[str, str]] = list(done)
        finished = 0
        started = time.monotonic()
        with open(runs_path, "a", encoding="utf-8") as handle:
            try:
                for task_rows in engine.map(tasks, shared) if tasks else iter(()):
                    for row in task_rows:
                        _append(handle, header, row)
                        rows.append({k: (f"{v:.10g}" if isinstance(v, float) else str(v)) for k, v in row.items()})
                    finished += 1
                    if progress is not None:
                        stopped = len({r["run"] for r in rows if r["complete"] != "True"})
                        negative = len({r["run"] for r in rows if int(r["negative_samples"]) > 0})
                        left_s = (time.monotonic() - started) / finished * (len(tasks) - finished)
                        progress(len(complete_runs) + finished, spec.runs,
                                 f"{stopped} runs stopped, {negative} negative, {left_s / 60:.1f} min left")
            finally:
                engine.close()
    finally:
        lock.close()
    rows.sort(key=lambda r: (int(r["run"]), spec.controllers.index(r["controller"])))
    return SweepResult(spec, rows, finished, len(complete_runs))


LOCK_FILE = ".gravcomp-sweep.lock"
"""Held by a running sweep in its folder: a second sweep into the folder is refused."""


def _lock(out_dir: Path) -> io.TextIOWrapper:
    """The folder's lock, held until closed; InputError when another sweep holds it."""
    import fcntl

    handle = open(out_dir / LOCK_FILE, "a")   # noqa: SIM115 - the open file is the lock, held until the sweep ends
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise InputError(out_dir, LOCK_FILE, "a folder no other sweep is running into") from None
    return handle


REST_SPEED_M_S = 1e-6
"""An interface slower than this in x and z is at rest [m/s] (the rests :func:`window` names)."""

WINDOW_END_SPEED_M_S = 0.005
"""A window may end with the arm slower than this [m/s] without a warning (:func:`window`): stopping
dead from it takes the rig ``v² / (2 a)`` = 12.5 µm past the arm at 1 m/s²."""


def window(reference: Any, start_s: float, end_s: float) -> Any:
    """The reference's samples with ``start_s ≤ t < end_s``, its clock starting at 0 (a shorter
    campaign); InputError when the window holds fewer than two samples, a warning naming the
    reference's rests when it ends with the arm moving (the arm then stops dead: the controllers'
    feed-forward runs on past it, 89.7 mm on one nominal-box run of a 0–60 s window, against
    0.16 mm on the same run to the rest at 40 s)."""
    t = reference.t_s
    keep = np.flatnonzero((t >= start_s - 1e-9) & (t < end_s - 1e-9))
    if len(keep) < 2:
        raise InputError("command line", "--window", f"a window within the campaign (0 to {t[-1]:g} s), got "
                         f"{start_s:g}:{end_s:g}")
    sl = slice(int(keep[0]), int(keep[-1]) + 1)

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[sl]

    speed = np.abs(reference.velocity[:, :, ::2]).max(axis=(1, 2))      # the interfaces' fastest x, z [m/s]
    if keep[-1] < len(t) - 1 and speed[keep[-1]] > WINDOW_END_SPEED_M_S:
        rest = speed <= REST_SPEED_M_S
        starts = np.flatnonzero(rest & ~np.concatenate([[False], rest[:-1]]))
        warnings.warn(f"--window {start_s:g}:{end_s:g}: the arm still moves at its end ({1e3 * speed[keep[-1]]:.0f} "
                      "mm/s): the simulated arm stops dead there, and a rig that follows the measured arm runs past it "
                      "(its feed-forward advances a sample a period; tracking errors near the end measure that, "
                      "not the rig); the reference is at rest from " + ", ".join(f"{t[i]:.1f}" for i in starts) + " s",
                      stacklevel=2)

    return dataclasses.replace(reference, t_s=t[sl] - t[sl][0], q=reference.q[sl], base=reference.base[sl],
                               position=reference.position[sl], velocity=reference.velocity[sl],
                               offsets=cut(reference.offsets), offset_rates=cut(reference.offset_rates),
                               tension_N=cut(reference.tension_N))


# --------------------------------------------------------------------------- the report


def summary(result: SweepResult) -> dict[str, Any]:
    """``sweep.json``'s content: the spec, counts, and the worst margin and tracking per controller."""
    out: dict[str, Any] = {"spec": result.spec.to_dict(), "runs": result.spec.runs, "rows": len(result.rows),
                           "negative_margin_rows": result.negative_rows, "stopped_rows": len(result.stopped_rows),
                           "controllers": {}}
    for name in result.spec.controllers:
        sel = [r for r in result.rows if r["controller"] == name]
        worst = np.array([float(r["worst_margin_mm"]) for r in sel])
        track = np.array([float(r["tracking_max_mm"]) for r in sel])
        out["controllers"][name] = {
            "runs": len(sel), "complete": sum(r["complete"] == "True" for r in sel),
            "worst_margin_mm": {"min": float(worst.min()), "p5": float(np.percentile(worst, 5)),
                                "median": float(np.median(worst))} if len(sel) else None,
            "tracking_max_mm": {"max": float(track.max()), "median": float(np.median(track))} if len(sel) else None,
            "stops": [{"run": int(r["run"]), "t_s": float(r["protective_stop_t_s"]), "reason": r["stop_reason"]}
                      for r in sel if r["complete"] != "True"]}
    return out


@dataclass(frozen=True)
class _Table:
    """One table of the report: its header and rows, already formatted (both renderings read it)."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


def _report(data: dict[str, Any]) -> tuple[str, str, list[_Table], list[str]]:
    """The report's parts, once: its title, the counts line, the tables and every stop's line."""
    spec = data["spec"]
    where = "the whole campaign" if spec["window_s"] is None else "{}–{} s".format(*spec["window_s"])
    title = f"Sweep: {data['runs']} runs, {', '.join(spec['controllers'])}"
    counts = (f"Design {spec['design']}, seed {spec['seed']}; window {where}. Rows with a negative true margin: "
              f"{data['negative_margin_rows']}; rows ended by a protective stop: {data['stopped_rows']}.")
    params = _Table(("parameter", "low", "high"), tuple((n, f"{lo:g}", f"{hi:g}") for n, lo, hi in spec["vary"]))
    rows, stops = [], []
    for name, c in data["controllers"].items():
        if c["worst_margin_mm"] is None:
            continue
        w, t = c["worst_margin_mm"], c["tracking_max_mm"]
        rows.append((name, str(c["runs"]), str(c["complete"]), f"{w['min']:.1f} / {w['p5']:.1f} / {w['median']:.1f}",
                     f"{t['max']:.4f} / {t['median']:.4f}"))
        stops += [f"{name} run {st['run']}: stopped at {st['t_s']:.2f} s: {st['reason']}" for st in c["stops"]]
    per_controller = _Table(("controller", "runs", "complete", "worst margin min / p5 / median [mm]",
                             "tracking max / median [mm]"), tuple(rows))
    return title, counts, [params, per_controller], stops


def report_markdown(data: dict[str, Any]) -> str:
    """``report.md``: :func:`_report`'s parts as markdown."""
    title, counts, tables, stops = _report(data)
    lines = [f"# {title}", "", counts, ""]
    for table in tables:
        lines += ["| " + " | ".join(table.header) + " |", "|" + "---|" * len(table.header)]
        lines += ["| " + " | ".join(row) + " |" for row in table.rows]
        lines.append("")
    if stops:
        lines += [*(f"- {stop}" for stop in stops), ""]
    lines.append("Figure: `worst_margin.png` (each run's worst margin against each varied parameter).")
    return "\n".join(lines) + "\n"


def report_html(data: dict[str, Any], figure_png: bytes) -> str:
    """``report.html``: the same parts on one self-contained page, the figure embedded."""
    import base64
    import html

    esc = html.escape
    title, counts, tables, stops = _report(data)
    body = [f"<h1>{esc(title)}</h1><p>{esc(counts)}</p>"]
    for table in tables:
        body.append("<table><tr>" + "".join(f"<th>{esc(c)}</th>" for c in table.header) + "</tr>"
                    + "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>" for row in table.rows)
                    + "</table>")
    if stops:
        body.append("<h2>Protective stops</h2><ul>" + "".join(f"<li>{esc(s)}</li>" for s in stops) + "</ul>")
    b64 = base64.b64encode(figure_png).decode("ascii")
    body.append(f'<figure><img alt="worst margin of each run" src="data:image/png;base64,{b64}"><figcaption>Each '
                "run's worst true margin against each varied parameter; red x: the run ended in a protective "
                "stop.</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;margin:1em 0}"
             "td,th{border:1px solid #999;padding:2px 6px;text-align:right}img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>gravcomp sweep</title><style>{style}"
            f"</style></head><body>{''.join(body)}</body></html>\n")


def write_report(result: SweepResult, out_dir: Path) -> dict[str, Any]:
    """``report.md``, ``report.html``, ``sweep.json`` and ``worst_margin.png``, all together or none."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gravcomp.pipeline.files import json_text, png_bytes, write_outputs

    data = summary(result)
    vary = result.spec.vary
    fig, axes = plt.subplots(1, len(vary), figsize=(3.2 * len(vary), 3.2), squeeze=False, sharey=True)
    for ax, (name, _, _) in zip(axes[0], vary, strict=True):
        for ctl in result.spec.controllers:
            sel = [r for r in result.rows if r["controller"] == ctl]
            x = [float(r[name]) for r in sel]
            y = [float(r["worst_margin_mm"]) for r in sel]
            ax.plot(x, y, "o", ms=3, label=ctl)
            stopped = [(float(r[name]), float(r["worst_margin_mm"])) for r in sel if r["complete"] != "True"]
            if stopped:
                ax.plot(*zip(*stopped, strict=True), "x", color="red", ms=6)
        ax.set(xlabel=f"{name} [{PARAMETERS[name].unit}]")
    axes[0][0].set_ylabel("worst true margin [mm]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Worst margin of each run (red x: ended by a protective stop)")
    fig.tight_layout()
    try:
        png = png_bytes(fig)      # drawn once, for the file and the HTML
    finally:
        plt.close(fig)
    write_outputs(out_dir, {"report.md": report_markdown(data), "sweep.json": json_text(data, out_dir / "sweep.json"),
                            "report.html": report_html(data, png)}, {}, images={"worst_margin.png": png})
    return data


def tasks_of(spec: SweepSpec) -> Iterable[SweepTask]:
    """Every run's task, in run order (what a sweep would run from scratch)."""
    values = design(spec)
    return (SweepTask(r, tuple(float(v) for v in values[r]), spec.seed * SEED_STRIDE + r) for r in range(spec.runs))
