"""``gravcomp sweep``: the design, both engines giving the same rows (a real process pool and a real
Dask LocalCluster), resuming after the sweep was killed mid-run, and bad input."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gravcomp.cli import main
from gravcomp.mpc.sweep import SweepSpec, design, run_campaign
from gravcomp.mpc.sweep_space import PARAMETERS, default_vary
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.errors import InputError
from tests.conftest import REPO

SMALL = ["--runs", "3", "--window", "0:3", "--jobs", "2"]
"""A small sweep: three runs of the first 3 s."""

RESULT_COLUMNS = ("run", "controller", "seed", "complete", "worst_margin_mm", "negative_samples", "tracking_max_mm",
                  "tracking_p95_mm", "protective_stop_t_s", "qp_solves", "fallbacks", "margins_dropped_steps",
                  "correction_yielded_steps", "guard_braked_steps", "safety_corrections")
"""What must be equal whichever engine ran a sweep (the wall time aside)."""


def _rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return sorted(rows, key=lambda r: int(r["run"]))


def _results(rows: list[dict[str, str]]) -> list[tuple[str, ...]]:
    names = [p for p in PARAMETERS]
    return [tuple(r[c] for c in (*RESULT_COLUMNS, *names)) for r in rows]


def test_the_design_fills_the_box_and_repeats_with_its_seed() -> None:
    spec = SweepSpec(runs=64, seed=3, vary=default_vary(), window_s=None, controllers=("mpc",))
    d = design(spec)
    assert d.shape == (64, len(PARAMETERS))
    for j, (_, lo, hi) in enumerate(spec.vary):
        assert np.all((d[:, j] >= lo) & (d[:, j] <= hi))
        # a Latin hypercube: one sample in each of the 64 strata of every parameter
        strata = np.floor((d[:, j] - lo) / (hi - lo) * 64).clip(0, 63)
        assert len(set(strata.astype(int))) == 64
    np.testing.assert_array_equal(d, design(spec))
    sobol = SweepSpec(runs=10, seed=3, vary=default_vary(), window_s=None, controllers=("mpc",), design="sobol")
    assert design(sobol).shape == (10, len(PARAMETERS))


def test_a_run_gets_its_parameters_and_each_axis_its_own_gain() -> None:
    campaign = load_campaign(default_campaign_path())
    names = ("delay_s", "gain", "noise_std_m")
    run = run_campaign(campaign, names, np.array([0.015, 1.04, 3e-6]), seed=7)
    assert run.plant.delay_s == 0.015 and run.plant.noise_std_m == 3e-6 and run.plant.seed == 7
    gains = np.array(run.plant.gain)
    assert gains.shape == (9,) and np.all(np.abs(gains - 1.0) <= 0.04 + 1e-12) and len(set(gains)) == 9
    assert run.plant.servo_lag_s == campaign.plant.servo_lag_s          # not varied: the campaign's


@pytest.mark.slow
def test_both_engines_give_the_same_rows_and_a_killed_sweep_resumes(tmp_path: Path, capsys) -> None:
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert main(["sweep", *SMALL, "-o", str(local)]) == 0
    assert "3 runs (0 done earlier, 3 now)" in capsys.readouterr().out
    assert main(["sweep", *SMALL, "--engine", "dask", "-o", str(dask)]) == 0
    capsys.readouterr()
    rows = _rows(local)
    assert [int(r["run"]) for r in rows] == [0, 1, 2] and all(r["complete"] == "True" for r in rows)
    assert all(int(r["negative_samples"]) == 0 for r in rows)
    assert _results(rows) == _results(_rows(dask))
    data = json.loads((local / "sweep.json").read_text())
    assert data["negative_margin_rows"] == 0 and data["controllers"]["mpc"]["complete"] == 3
    assert (local / "worst_margin.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (local / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "data:image/png;base64," in page and "delay_s" in page
    # the same arguments again: nothing to run
    assert main(["sweep", *SMALL, "-o", str(local)]) == 0
    assert "3 done earlier, 0 now" in capsys.readouterr().out

    # killed after its first row: the rerun runs only what is missing, and the rows are the same
    killed = tmp_path / "killed"
    args = ["sweep", "--runs", "4", "--window", "0:10", "--jobs", "1", "-o", str(killed)]
    proc = subprocess.Popen([sys.executable, "-m", "gravcomp", *args], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        runs = killed / "runs.csv"
        if runs.exists() and len(runs.read_text().splitlines()) >= 2:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)          # the sweep and its workers, as a kill -9 of the session would
    proc.wait(timeout=60)
    before = len(_rows(killed))
    assert 1 <= before < 4, "the sweep was not killed between its first and its last run: nothing was tested"
    assert main(args) == 0
    assert f"{before} done earlier, {4 - before} now" in capsys.readouterr().out
    whole = tmp_path / "whole"
    assert main(["sweep", "--runs", "4", "--window", "0:10", "--jobs", "2", "-o", str(whole)]) == 0
    assert _results(_rows(killed)) == _results(_rows(whole))


@pytest.mark.parametrize(("argv", "expected"), [
    (["--vary", "arm_speed_error=0:0.5"], "--vary arm_speed_error: a range the plant accepts (speed_error: a share"),
    (["--vary", "measurement_noise_m=-1:0"], "--vary measurement_noise_m: a range 0 ≤ LO ≤ HI"),
    (["--vary", "delay_s=0.02:0.01"], r"--vary delay_s: a range 0 ≤ LO ≤ HI"),
    (["--vary", "bogus=0:1"], "one of delay_s, servo_lag_s"),
    (["--vary", "delay_s=a:b"], "NAME=LO:HI with numbers"),
    (["--window", "5:1"], "0 ≤ start < end"),
    (["--runs", "0"], "number of runs"),
    (["--engine", "spark"], "local, dask or dask://HOST:PORT"),
    (["--controllers", "mpc,foo"], "distinct names from"),
    (["--vary", "delay_s=1:2"], "--vary delay_s: a range the plant accepts (delay_s: a delay in [0,"),
    (["--seed", "-1"], "--seed: a seed in [0, 2^32)"),
    (["--window", "1000:2000"], "--window: a window within the campaign"),
    (["--jobs", "0"], "--jobs: a number of workers in [1, 256]"),
])
def test_bad_sweep_input_is_one_line_and_writes_nothing(tmp_path: Path, capsys, argv: list[str],
                                                        expected: str) -> None:
    out = tmp_path / "out"
    assert main(["sweep", *argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gravcomp: error:") and expected in err[0], err
    assert not out.exists()


def test_another_sweep_into_the_same_folder_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    spec = SweepSpec(runs=2, seed=1, vary=default_vary(), window_s=(0.0, 1.0), controllers=("mpc",))
    (out / "sweep-spec.json").write_text(json.dumps(spec.to_dict()))
    assert main(["sweep", "--runs", "3", "--window", "0:1", "-o", str(out)]) == 2
    assert "another sweep was run into this folder" in capsys.readouterr().err
    with pytest.raises(InputError):
        SweepSpec(runs=2, seed=1, vary=(), window_s=None, controllers=("mpc",))


def test_the_progress_bar_shows_what_the_sweep_counts_so_far() -> None:
    import io

    from gravcomp.pipeline.progress import SHOW_AFTER_S, Progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    bar = Progress("sweep", stream)
    bar.start -= 2 * SHOW_AFTER_S                    # past the delay before a bar shows
    bar(3, 10, "1 stopped, 0 negative, 0.5 min left")
    assert "sweep [#########" in stream.getvalue() and " 30% 1 stopped, 0 negative, 0.5 min left" in stream.getvalue()
    bar.close()
    assert stream.getvalue().endswith("\r") and not bar.drawn


def test_a_sweep_into_a_locked_folder_is_refused_and_the_error_crosses_processes(tmp_path: Path, capsys) -> None:
    import fcntl
    import pickle

    from gravcomp.mpc.sweep import LOCK_FILE

    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK_FILE, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["sweep", "--runs", "1", "--window", "0:0.5", "-o", str(out)]) == 2
    assert "a folder no other sweep is running into" in capsys.readouterr().err
    assert not (out / "runs.csv").exists()
    err = pickle.loads(pickle.dumps(InputError("f.toml", "key", "a number")))
    assert (err.source, err.where, err.expected, str(err)) == ("f.toml", "key", "a number", "f.toml: key: a number")


def test_a_window_that_ends_with_the_arm_moving_is_named_with_the_rests(reference) -> None:
    """The default campaign moves at 28 mm/s 3 s in and rests from 40 s (its second keyframe): a
    window to 3 s warns, naming the rests; one to 40 s, at rest, does not."""
    import warnings

    from gravcomp.mpc.sweep import window

    rests = r"--window 0:3: the arm still moves at its end \(28 mm/s\).* 0.0, 40.0, 70.0, "
    with pytest.warns(UserWarning, match=rests):
        short = window(reference, 0.0, 3.0)
    assert short.samples == 300
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert window(reference, 0.0, 40.0).samples == 4000
        assert window(reference, 310.0, 332.0).samples == 2200    # 2.5 µm/s at its last sample: no warning


JUMP_MM = 300.0
"""A ``reference-jump``'s default step [mm]."""


def test_a_campaign_jump_is_applied_once_in_a_sweep(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    """A campaign's ``reference-jump`` (0.3 m at 2–3 s): the sweep's runs see the arm jump 0.3 m,
    once. The sweep used to hand its rehearsals the jumped reference, which they jumped again: a
    tracking error of 600.0 mm. Now it is the jump's, plus what the run's arm, started up to 0.2 s
    off its plan (the nominal box), moves while the rig follows the planned jump (319.6 mm)."""
    with open(campaign_copy, "a") as fh:
        fh.write('\n[[faults]]\nname = "reference-jump"\nstart_s = 2.0\nend_s = 3.0\n')
    out = tmp_path / "sweep"
    assert main(["sweep", str(campaign_copy), "--runs", "1", "--window", "0:6", "--jobs", "1",
                 "--controllers", "mpc", "-o", str(out)]) in (0, 1)
    capsys.readouterr()
    (row,) = _rows(out)
    assert row["complete"] == "True" and row["protective_stop_t_s"] == ""
    assert 0.9 * JUMP_MM <= float(row["tracking_max_mm"]) < 1.5 * JUMP_MM
