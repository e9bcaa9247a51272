"""The library as a user meets it: ``import gravcomp`` (installed under one name), the README's
example, a controller of one's own through ``gravcomp.rehearse``, and the default rehearsal's
metrics against the stored ones (no change of behaviour unless re-recorded on purpose)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

import gravcomp
from gravcomp.cli import main
from tests.conftest import REPO

STORED_METRICS = REPO / "tests" / "data" / "default_metrics.json"
"""The default rehearsal's metrics (wall and step times removed); re-record with
``python -m tests.test_api`` when behaviour changes on purpose, and say why in the closing note."""

METRICS_TOL = 1e-9
"""Relative (and absolute, below 1) agreement of every stored figure."""

TIMING_KEYS = ("wall_time_s", "step_time_ms")
"""Metrics that measure the machine, not the rehearsal."""


def _differences(stored: object, now: object, where: str = "") -> list[str]:
    """Every place where two metrics trees differ (numbers beyond :data:`METRICS_TOL`)."""
    if isinstance(stored, dict) and isinstance(now, dict):
        out = [f"{where}.{k}: only in one" for k in set(stored) ^ set(now)]
        for k in set(stored) & set(now):
            out += _differences(stored[k], now[k], f"{where}.{k}")
        return out
    if isinstance(stored, list) and isinstance(now, list):
        if len(stored) != len(now):
            return [f"{where}: {len(stored)} items, now {len(now)}"]
        pairs = enumerate(zip(stored, now, strict=True))
        return [d for i, (a, b) in pairs for d in _differences(a, b, f"{where}[{i}]")]
    if isinstance(stored, float | int) and isinstance(now, float | int) and not isinstance(stored, bool):
        ok = abs(stored - now) <= METRICS_TOL * max(1.0, abs(stored))
        return [] if ok else [f"{where}: {stored!r}, now {now!r}"]
    return [] if stored == now else [f"{where}: {stored!r}, now {now!r}"]


def default_metrics() -> dict[str, dict]:
    """The default rehearsal's metrics, timings removed."""
    rehearsal = gravcomp.rehearse(gravcomp.load_campaign())
    return {name: {k: v for k, v in m.to_dict().items() if k not in TIMING_KEYS}
            for name, m in rehearsal.metrics.items()}


@pytest.mark.slow
def test_default_rehearsal_metrics_equal_the_stored_ones() -> None:
    stored = json.loads(STORED_METRICS.read_text())
    diffs = _differences(stored, json.loads(json.dumps(default_metrics())))
    assert not diffs, "\n".join(diffs[:20])


def test_the_differences_of_metrics_are_found() -> None:
    a = {"x": {"y": 1.0, "z": [1, 2]}, "s": "mpc"}
    assert _differences(a, a) == []
    assert _differences(a, {"x": {"y": 1.0 + 1e-12, "z": [1, 2]}, "s": "mpc"}) == []
    assert _differences(a, {"x": {"y": 1.0 + 1e-6, "z": [1, 2]}, "s": "mpc"}) == [".x.y: 1.0, now 1.000001"]
    assert len(_differences(a, {"x": {"y": 1.0, "z": [1]}, "s": "pid"})) == 2


def test_controllers_and_outputs_side_by_side_are_the_serial_ones(campaign, reference, tmp_path: Path) -> None:
    """Two processes started before (as ``gravcomp rehearse`` starts them, ``jobs=2`` starts its own
    the same way): the controllers run in them, each built there, and then the outputs are written
    in them: the same logs to the bit, the same metrics but the machine's timings, the same files
    (the logs' step times aside)."""
    import csv

    from gravcomp.mpc.sweep import window
    from gravcomp.mpc.workers import Workers

    ref = window(reference, 0.0, 40.0)     # the arm at rest at both ends
    names = ["mpc", "pid"]
    serial = gravcomp.rehearse(campaign, names, reference=ref)
    with Workers(2) as workers:
        side = gravcomp.rehearse(campaign, names, reference=ref, workers=workers)
        two = side.write(tmp_path / "two", workers=workers)
    assert list(side.runs) == names
    for name in names:
        a, b = serial.runs[name].log, side.runs[name].log
        for column in ("t_s", "command", "position", "states", "margins", "path", "status", "violation",
                       "iterations", "corrected", "guard_braked"):
            np.testing.assert_array_equal(getattr(a, column), getattr(b, column), err_msg=f"{name} {column}")
        untimed = [{k: v for k, v in r.runs[name].metrics.to_dict().items() if k not in TIMING_KEYS}
                   for r in (serial, side)]
        assert _differences(*untimed) == [] and untimed[0] == untimed[1]
    one = serial.write(tmp_path / "one")
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    assert len(files) > 20
    for name in names:
        rows = [list(csv.DictReader((folder / name / "log.csv").open())) for folder in (one, two)]
        assert len(rows[0]) == len(rows[1]) == len(ref.t_s)
        for a, b in zip(*rows, strict=True):
            assert {k: v for k, v in a.items() if k != "step_ms"} == {k: v for k, v in b.items() if k != "step_ms"}


def test_readme_python_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    text = (REPO / "README.md").read_text()
    block = re.search(r"<!-- python-api-example[^>]*-->\n```python\n(.*?)```", text, re.S)
    assert block is not None
    monkeypatch.chdir(tmp_path)
    exec(compile(block.group(1), "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("True ")
    assert {line.split()[0] for line in out[1:]} == {"hold", "pid"}
    written = tmp_path / "gravcomp-out" / "api"
    assert {"check", "hold", "pid", "comparison.md", "report.html"} <= {p.name for p in written.iterdir()}
    assert "| hold |" in (written / "comparison.md").read_text() or "hold" in (written / "comparison.md").read_text()


class Follow:
    """A controller with only ``reset`` and ``step``: each unit on its reference, offsets held
    where they started, every command within the axes' speed (no info returned)."""

    def __init__(self, reference: gravcomp.Reference) -> None:
        self.reference = reference
        self.calls: list[int] = []

    def reset(self, positions_m: np.ndarray) -> None:
        self.offsets = np.asarray(positions_m)[1::3].copy()

    def step(self, measurement: gravcomp.Measurement) -> np.ndarray:
        self.calls.append(measurement.k)
        p = self.reference.position[min(measurement.k + 1, self.reference.samples - 1)]
        return np.column_stack([p[:, 0] - self.offsets, self.offsets, p[:, 2]]).ravel()


def test_a_controller_of_ones_own_runs_and_appears_in_the_comparison(campaign, reference, tmp_path: Path) -> None:
    head = reference.head(800)
    mine = Follow(head)
    rehearsal = gravcomp.rehearse(campaign, {"follow": mine, "pid": gravcomp.PIDController(campaign, head)},
                                  reference=head)
    run = rehearsal.runs["follow"]
    assert mine.calls == list(range(len(mine.calls))) and len(mine.calls) == run.log.controlled
    assert set(run.log.path[: run.log.controlled]) == {"custom"}
    assert run.metrics.preset == "custom" and run.metrics.qp_solver == "none"
    if run.metrics.protective_stop is None:
        assert run.log.controlled == len(head.t_s)
    assert run.metrics.negative_margin_samples == 0
    out = rehearsal.write(tmp_path / "out")
    md = (out / "comparison.md").read_text()
    assert "follow" in md and "pid" in md
    assert json.loads((out / "follow" / "metrics.json").read_text())["steps"] == run.log.controlled


def test_a_controller_that_raises_is_stopped_not_trusted(campaign, reference) -> None:
    class Broken(Follow):
        def step(self, measurement: gravcomp.Measurement) -> np.ndarray:
            if measurement.k == 50:
                raise RuntimeError("lost the plot")
            return super().step(measurement)

    head = reference.head(400)
    run = gravcomp.rehearse(campaign, {"broken": Broken(head)}, reference=head).runs["broken"]
    stop = run.metrics.protective_stop
    assert stop is not None and "RuntimeError: lost the plot" in stop.reason
    assert run.log.controlled == 50 and run.log.margins.min() >= 0.0


class CountsNothing:
    """A plant of one's own around the simulated one: its measurements all say k = 0 and carry a
    bias; the loop gives the controller its own index anyway."""

    def __init__(self, campaign: gravcomp.Campaign, start: np.ndarray) -> None:
        self.inner = gravcomp.Plant.for_campaign(campaign, start)

    def _biased(self, m: gravcomp.Measurement) -> gravcomp.Measurement:
        return gravcomp.Measurement(k=0, t_s=m.t_s, positions_m=m.positions_m + 1e-6, valid=m.valid)

    @property
    def true_positions(self) -> np.ndarray:
        return self.inner.true_positions

    @property
    def at_rest(self) -> bool:
        return self.inner.at_rest

    def measure(self) -> gravcomp.Measurement:
        return self._biased(self.inner.measure())

    def interlock(self) -> gravcomp.Measurement:
        return self.inner.interlock()

    def step(self, command: np.ndarray) -> gravcomp.Measurement:
        return self._biased(self.inner.step(command))

    def brake(self) -> None:
        self.inner.brake()


def test_a_plant_of_ones_own_with_measurement_faults(campaign, reference) -> None:
    head = reference.head(600)
    mine = Follow(head)
    rehearsal = gravcomp.rehearse(campaign, {"follow": mine}, faults=["dropout@1:2"], reference=head,
                                  plant=CountsNothing)
    run = rehearsal.runs["follow"]
    assert mine.calls == list(range(run.log.controlled)) and run.log.controlled == 600
    assert run.metrics.faults[0].name == "dropout" and run.metrics.negative_margin_samples == 0
    with pytest.raises(gravcomp.InputError, match="faults: stuck-axis: a plant with set_health"):
        gravcomp.rehearse(campaign, {"follow": Follow(head)}, faults=["stuck-axis@1:2"], reference=head,
                          plant=CountsNothing)
    with pytest.raises(gravcomp.InputError, match="plant: object: a plant with true_positions, at_rest"):
        gravcomp.rehearse(campaign, {"follow": Follow(head)}, reference=head, plant=lambda c, s: object())


class Blind(Follow):
    """Follows the reference but records what it was told about the axes."""

    def step(self, measurement: gravcomp.Measurement) -> np.ndarray:
        if measurement.valid is not None:
            self.lost = np.isnan(measurement.positions_m) == ~measurement.valid
        return super().step(measurement)


def test_a_dropout_blanks_what_did_not_arrive(campaign, reference) -> None:
    head = reference.head(300)
    blind = Blind(head)
    gravcomp.rehearse(campaign, {"blind": blind}, faults=["dropout@1:1.5"], reference=head)
    assert blind.lost.all()


def test_a_reused_controller_keeps_no_solver_fault(campaign, reference) -> None:
    head = reference.head(400)
    mpc = gravcomp.MPCController(campaign, head)
    failed = gravcomp.rehearse(campaign, {"mpc": mpc}, faults=["solver-fail@1:2"], reference=head)
    again = gravcomp.rehearse(campaign, {"mpc": mpc}, reference=head)
    assert failed.metrics["mpc"].solver.fallbacks >= 100
    assert again.metrics["mpc"].solver.fallbacks < failed.metrics["mpc"].solver.fallbacks - 90


def test_an_object_without_step_is_refused(campaign, reference) -> None:
    with pytest.raises(gravcomp.InputError, match="controllers: nothing: an object with reset"):
        gravcomp.rehearse(campaign, {"nothing": object()}, reference=reference.head(100))
    with pytest.raises(gravcomp.InputError, match="controllers: 'check'"):
        gravcomp.rehearse(campaign, {"check": Follow(reference)}, reference=reference.head(100))


def test_version_and_bare_command(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"gravcomp {gravcomp.__version__}"
    assert main([]) == 0
    assert "rehearse" in capsys.readouterr().out


def test_every_public_name_resolves_and_the_import_is_light(tmp_path: Path) -> None:
    probe = ("import sys, gravcomp; heavy = [m for m in ('pinocchio', 'matplotlib', 'clarabel', 'daqp') "
             "if m in sys.modules]; missing = [n for n in gravcomp.__all__ if getattr(gravcomp, n, None) is None]; "
             "print(heavy, missing)")
    done = _python_outside(probe, tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[] []"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        gravcomp.nope  # noqa: B018


def _python_outside(code: str, cwd: Path, env_path: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    args = [sys.executable, "-c", code]
    if env_path is not None:   # an isolated interpreter: this path and the standard library only
        env["PYTHONPATH"] = env_path
        args = [sys.executable, "-S", "-c", code]
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


PROBE = ("import importlib.util, gravcomp; "
         "print(gravcomp.load_campaign().rig.period_s, gravcomp.__version__); "
         "print([m for m in ('pipeline', 'mpc', 'cli') if importlib.util.find_spec(m) is not None])")


def test_the_editable_install_has_one_top_level_name(tmp_path: Path) -> None:
    done = _python_outside(PROBE, tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [f"0.01 {gravcomp.__version__}", "[]"]


@pytest.mark.slow
def test_the_wheel_installs_gravcomp_and_nothing_else(tmp_path: Path) -> None:
    wheels, site, src = tmp_path / "wheels", tmp_path / "site", tmp_path / "src"
    # built from a copy: the build writes its intermediate folders into the source tree
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".*", "build", "dist", "*.egg-info", "__pycache__",
                                                             "gravcomp-out"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                            "-w", str(wheels), str(src)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr
    wheel = next(wheels.glob("gravcomp-*.whl"))
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                              str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr
    packages = sorted(p.name for p in site.iterdir() if p.name != "bin" and not p.name.endswith(".dist-info"))
    assert packages == ["gravcomp"] and (site / "bin" / "gravcomp").is_file()
    deps = sysconfig.get_paths()["purelib"]
    done = _python_outside(PROBE, tmp_path, f"{site}{os.pathsep}{deps}")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [f"0.01 {gravcomp.__version__}", "[]"]
    assert (site / "gravcomp" / "py.typed").is_file()


if __name__ == "__main__":   # re-record the stored metrics (behaviour changed on purpose)
    STORED_METRICS.write_text(json.dumps(default_metrics(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {STORED_METRICS}")
