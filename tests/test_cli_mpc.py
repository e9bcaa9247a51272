"""``gravcomp model`` and ``gravcomp rehearse`` end to end on the default campaign."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from gravcomp.cli import main
from gravcomp.mpc.outputs import FIGURES, log_columns


def test_model_json_is_a_design_review(capsys) -> None:
    assert main(["model", "--json"]) == 0
    review = json.loads(capsys.readouterr().out)
    assert review["controllability_rank"]["extended"] == 9 and review["controllability_rank"]["original"] == 6
    assert len(review["A"]) == 11 and len(review["B"][0]) == 9 and len(review["disturbance_gain"]) == 11
    assert review["qp_variables"] == 30  # tracking-priority: the offsets' increments over N = 10
    eig = [e["abs"] for e in review["closed_loop_eigenvalues"]]
    # the two output modes (states 10-11) stay at 1; every other mode is strictly stable
    assert sorted(eig)[-2:] == pytest.approx([1.0, 1.0], abs=1e-9) and sorted(eig)[-3] < 1.0


def test_model_readable_summary(capsys) -> None:
    assert main(["model", "--preset", "paper"]) == 0
    out = capsys.readouterr().out
    assert "controllability rank: extended 9 of 11" in out and "90 variables" in out


def test_model_refuses_a_tracking_gain_the_delay_makes_unstable(campaign_copy, capsys) -> None:
    """The review checks the settings the MPC would refuse (mpc_preset): a tracking gain of 1.0
    through the default rig's delay is unstable (z² − z + 1 has roots on the unit circle), one line,
    exit 2; the paper's preset has no such estimate and is reviewed."""
    text = campaign_copy.read_text()
    campaign_copy.write_text(text.replace("tracking_gain = 0.25", "tracking_gain = 1.0", 1))
    assert main(["model", str(campaign_copy)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.tracking_gain" in err[0] and "stable through a delay" in err[0]
    assert main(["model", str(campaign_copy), "--preset", "paper"]) == 0


def test_model_loads_neither_the_kernels_nor_scipy_nor_pinocchio() -> None:
    """``gravcomp model`` reads the condensed QP (``mpc.condensed``), not the controller: numba,
    SciPy and Pinocchio are 0.7 s of imports it does not need (issue 16's budget of 0.5 s)."""
    import subprocess
    import sys

    code = ("import sys; from gravcomp.cli import main; assert main(['model']) == 0; "
            "print(sorted(m for m in ('numba', 'scipy', 'pinocchio', 'gravcomp.mpc.controller') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.splitlines()[-1] == "[]"


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    out = tmp_path_factory.mktemp("rehearse")
    code = main(["rehearse", "-o", str(out)])   # mpc, pid, reactive and spread
    return code, out


@pytest.mark.slow
def test_rehearse_default_campaign_meets_its_targets(rehearsal) -> None:
    code, out = rehearsal
    assert code == 0
    metrics = json.loads((out / "mpc" / "metrics.json").read_text())
    assert metrics["steps"] == 33_201 and metrics["preset"] == "tracking-priority"
    assert set(metrics["tracking_error_mm"]) == {"xc1", "xc3", "xc5", "zc1", "zc3", "zc5"}
    assert all(v["max"] <= 1.0 for v in metrics["tracking_error_mm"].values())
    assert metrics["negative_margin_samples"] == 0 and metrics["tracking_traded"] is False
    assert set(metrics["states_mm"]) == {"s7", "s8", "s9", "s10", "s11"}
    assert set(metrics["solver"]) >= {"fast_path_share", "qp_solves", "failures", "fallbacks", "safety_corrections"}
    assert set(metrics["step_time_ms"]) == {"p50", "p99", "max"}
    assert metrics["feasibility"]["feasible"] is True


@pytest.mark.slow
def test_rehearse_log_and_figures(rehearsal) -> None:
    _, out = rehearsal
    with open(out / "mpc" / "log.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == log_columns() and len(rows) == 33_202
    assert {r[-3] for r in rows[1:]} <= {"fast", "qp", "fallback"}
    metrics = json.loads((out / "mpc" / "metrics.json").read_text())
    # the metrics are the log's: recompute the worst margin from the CSV
    a1 = min(float(r[rows[0].index("a1_m")]) for r in rows[1:])
    assert a1 * 1e3 == pytest.approx(metrics["min_margin_mm"]["a1"], abs=1e-6)
    for name in FIGURES:
        assert (out / "mpc" / name).read_bytes()[:4] == b"\x89PNG"
    assert (out / "check" / "report.json").is_file()
    report = (out / "mpc" / "report.md").read_text()
    assert "Feasibility check: FEASIBLE" in report and "| xc1 |" in report


def test_rehearse_refuses_a_bad_campaign_and_writes_nothing(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    from tests.conftest import replace_in

    replace_in(campaign_copy, 'preset = "tracking-priority"', 'preset = "fastest"')
    out = tmp_path / "out"
    assert main(["rehearse", str(campaign_copy), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller.preset" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_rehearse_compares_the_four_controllers(rehearsal) -> None:
    _, out = rehearsal
    table = json.loads((out / "comparison.json").read_text())
    assert list(table) == ["mpc", "pid", "reactive", "spread"]
    for name in table:
        assert table[name] == json.loads((out / name / "metrics.json").read_text())
        assert (out / name / "log.csv").is_file()
        assert table[name]["negative_margin_samples"] == 0   # the baselines keep the safety layer
    # the paper's expectation, checked on this campaign: the MPC tracks better than both
    for other in ("pid", "reactive"):
        for traj, v in table["mpc"]["tracking_error_mm"].items():
            assert v["max"] < table[other]["tracking_error_mm"][traj]["max"], (other, traj)
    assert (out / "report.html").stat().st_size > 0 and "The MPC beats pid" in (out / "comparison.md").read_text()


def test_rehearse_bad_controllers_option(tmp_path: Path, capsys) -> None:
    assert main(["rehearse", "--controllers", "mpc,lqr", "-o", str(tmp_path / "o")]) == 2
    assert "--controllers" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("jobs", ["0", "257"])
def test_rehearse_bad_jobs_option(tmp_path: Path, capsys, jobs: str) -> None:
    assert main(["rehearse", "--jobs", jobs, "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--jobs: a number of workers in [1, 256]" in err[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_mpc_tracks_the_optimal_avoidance_plan(rehearsal) -> None:
    """Issue 9's figures on the default campaign: margins near the best achievable, balance near
    the plan's, tracking kept, no stop; better than the PID and reactive baselines on each."""
    code, out = rehearsal
    assert code == 0
    table = json.loads((out / "comparison.json").read_text())
    check = json.loads((out / "check" / "report.json").read_text())
    mpc = table["mpc"]
    worst = min(mpc["min_margin_mm"].values())
    assert worst >= 300.0 and worst <= 1e3 * check["min_margin_m"] + 1e-6   # never above m*
    assert mpc["margin_efficiency"]["share_95"] >= 0.99
    assert mpc["negative_margin_samples"] == 0 and mpc["protective_stop"] is None
    # the plan lies inside the MPC's braking envelope: its margin rows never have to be dropped
    assert mpc["solver"]["margins_dropped_steps"] == 0 and mpc["solver"]["relaxed_margin_steps"] == 0
    assert max(v["max"] for v in mpc["tracking_error_mm"].values()) <= 0.01
    bal = mpc["balance_mm"]
    assert max(bal["s10"]["max"], bal["s11"]["max"]) <= 650.0 and max(bal["s10"]["std"], bal["s11"]["std"]) <= 60.0
    # no schedule within the winch limits balances better than the bound
    assert max(bal["s10"]["max"], bal["s11"]["max"]) >= mpc["balance_bound_mm"] - 1e-6
    assert mpc["balance_bound_mm"] == pytest.approx(1e3 * check["balance_bound_m"], abs=1e-9)
    for other in ("pid", "reactive"):
        o = table[other]
        assert worst > min(o["min_margin_mm"].values()), other
        for s in ("s10", "s11"):
            assert bal[s]["max"] < o["balance_mm"][s]["max"] and bal[s]["std"] < o["balance_mm"][s]["std"], other
    # the spread layout holds m* exactly: its worst margin is the check's
    assert min(table["spread"]["min_margin_mm"].values()) == pytest.approx(1e3 * check["min_margin_m"], abs=0.05)
