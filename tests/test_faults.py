"""Faults in the rehearsal: each one injected on a short campaign, its figures reported."""

from __future__ import annotations

import math
import re

import pytest

from gravcomp.cli import main
from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.pipeline.campaign import FAULT_NAMES, parse_fault
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.feasibility import check_campaign

STEPS = 3500
"""The short campaign: the first 35 s of Table 2."""

WINDOW = "@20:22"


@pytest.fixture(scope="module")
def check(reference, campaign):
    return check_campaign(campaign, reference)


def rehearse(campaign, reference, check, spec: str):
    """The MPC as ``gravcomp rehearse`` runs it: tracking the plan of the check of the reference
    it is given (a reference jump is part of that reference)."""
    fault = parse_fault(spec)
    jumped = jumped_reference(reference, (fault,))
    if jumped is not reference:
        check = check_campaign(campaign, jumped)
    res = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, check), campaign, jumped, check,
                              (fault,), steps=STEPS)
    return res, res.metrics.faults[0]


# faults after which the rig can still avoid and track: margins stay ≥ 0, tracking recovers
RECOVERING = ("dropout", "noise-burst", "solver-fail", "reference-jump", "stuck-axis", "slow-axis",
              "delay-mismatch")


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "reference-jump" else n
                                  for n in FAULT_NAMES])
def test_every_fault_is_reported(campaign, reference, check, name: str) -> None:
    res, f = rehearse(campaign, reference, check, name + WINDOW)
    assert f.name == name and (f.start_s, f.end_s) == (20.0, 22.0) and f.what_happened
    assert math.isfinite(f.worst_margin_mm) and f.tracking_error_during_mm >= 0
    if name in RECOVERING:
        assert not f.negative_margin and f.worst_margin_mm > 0
        assert res.metrics.protective_stop is None and f.recovery_time_s is not None
    if name == "dropout":
        assert f.estimated == 200 and res.counts["estimated"] == 200
    if name == "solver-fail":
        # the fallback extends the last plan: each unit stays on its feed-forward (beam + planned
        # offset), so tracking holds through 2 s without a solver
        assert f.fallbacks == 200 and f.tracking_error_during_mm < 1.0
    if name == "reference-jump":
        # the rig cannot jump: the error is the 300 mm step less what it closed in advance (the MPC's
        # correction yields to the limits over its horizon, so it starts toward the step: 291 mm)
        assert 0.9 * 300.0 <= f.tracking_error_during_mm <= 300.0 + 1.0
    if name == "noise-burst":
        assert f.tracking_error_during_mm < 1.0
    # no fault drives the rig into a collision: either it rides the fault out or it is stopped
    assert res.metrics.negative_margin_samples == 0
    if res.metrics.protective_stop is not None:
        assert name not in RECOVERING and res.metrics.protective_stop.t_s >= 20.0


def test_fault_specs_are_checked() -> None:
    assert parse_fault("noise-burst@3.5:4").end_s == 4.0
    for bad in ("melt@1", "dropout@x", "dropout@5:3"):
        with pytest.raises(InputError, match=f"^fault: {re.escape(bad)}: "):
            parse_fault(bad)
        with pytest.raises(InputError, match=f"^command line: --fault {re.escape(bad)}: "):
            parse_fault(bad, ("command line", f"--fault {bad}"))


@pytest.mark.slow
def test_rehearse_with_a_fault_from_the_command_line(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    assert main(["rehearse", "--controllers", "mpc", "-o", str(out), "--fault", "solver-fail@20:22"]) == 0
    printed = capsys.readouterr().out
    assert "fault solver-fail 20-22 s" in printed
    assert "| solver-fail | 20–22 |" in (out / "mpc" / "report.md").read_text()


def test_faults_in_the_campaign_file(campaign_copy, tmp_path, capsys) -> None:
    with open(campaign_copy, "a") as fh:
        fh.write('\n[[faults]]\nname = "noise-burst"\nstart_s = 5.0\nend_s = 6.0\nfactor = 10.0\n')
    from gravcomp.pipeline.campaign import load_campaign

    faults = load_campaign(campaign_copy).faults
    assert len(faults) == 1 and faults[0].factor_or_default == 10.0
    with open(campaign_copy, "a") as fh:
        fh.write('\n[[faults]]\nname = "overheat"\n')
    assert main(["model", str(campaign_copy)]) == 2
    assert "faults[1].name" in capsys.readouterr().err
