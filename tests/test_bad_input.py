"""Every command refuses bad input the same way: exit 2, one line on stderr naming the file and
the row, column or key, no traceback, nothing written, an earlier output left as it was."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cli import main
from tests.conftest import replace_in

COMMANDS = {
    "reference": lambda camp, out: ["reference", str(camp), "-o", str(out / "ref.csv")],
    "check": lambda camp, out: ["check", str(camp), "-o", str(out)],
    "place": lambda camp, out: ["place", str(camp), "--yaw-steps", "4", "--grid", "1", "--write",
                                str(out / "placed.toml")],
    "model": lambda camp, out: ["model", str(camp), "--json"],
    "rehearse": lambda camp, out: ["rehearse", str(camp), "-o", str(out), "--controllers", "mpc"],
}

TOML = "campaign.toml"
CSV = "keyframes.csv"
URDF = "space_arm_7dof.urdf"

# (file edited, old text, new text, what the one line must say)
CASES = {
    "toml syntax": (TOML, "[rig.beam]", "[rig.beam", r"campaign\.toml: not valid TOML"),
    "toml unknown key": (TOML, "shape_factor = 2.0", "shape_factor = 2.0\nshape_facter = 2.0",
                         r"rig\.shape_facter: unknown key"),
    "toml wrong type": (TOML, "horizon_steps = 10", 'horizon_steps = "ten"', r"controller\.horizon_steps: an integer"),
    "toml missing value": (TOML, "period_s = 0.01", "", r"rig\.period_s: missing"),
    "toml negative value": (TOML, "slider_travel_m = 0.7", "slider_travel_m = -0.7",
                            r"rig\.slider_travel_m: a positive"),
    "toml delay not whole periods": (TOML, "delay_s = 0.01", "delay_s = 0.013", r"rig\.delay_s: a whole number"),
    "toml min above max": (TOML, "travel_max_m = 6.0", "travel_max_m = -7.0", r"rig\.beam\.travel_min_m: less than"),
    "toml missing path": (TOML, 'keyframes = "keyframes.csv"', 'keyframes = "gone.csv"',
                          r"campaign\.keyframes: an existing file"),
    "csv empty": (CSV, None, "", r"keyframes\.csv: empty file"),
    "csv missing column": (CSV, ",j5_deg", ",j5_dog", r"keyframes\.csv: column 6 'j5_dog'"),
    "csv unknown unit": (CSV, "base_z_mm", "base_z_in", r"keyframes\.csv: column 10 'base_z_in': unknown unit suffix"),
    "csv nan": (CSV, "\n30,-180,0,0,", "\n30,-180,NaN,0,", r"keyframes\.csv: row 5, column 'j2_deg': a finite number"),
    "csv non-numeric": (CSV, "\n20,-120,-23.18,-48.81,114.98,-30", "\n20,-120,-23.18,-48.81,114.98,x",
                        r"keyframes\.csv: row 6, column 'j5_deg': a number"),
    "csv zero duration": (CSV, "\n10,-120,-23.18,-48.81,114.98,11.02,-62.64,0,",
                          "\n0,-120,-23.18,-48.81,114.98,11.02,-62.64,0,", r"row 8, column 'duration_s': a positive"),
    "csv joint beyond limit": (CSV, "\n30,-270,-172.45", "\n30,-301,-172.45",
                               r"row 14, column 'j1_deg': joint joint1 within its URDF limits \[-300, 300\], got -301"),
    "urdf not xml": (URDF, "</robot>", "", r"space_arm_7dof\.urdf: line \d+, column \d+: well-formed XML"),
    "urdf lacks an interface link": (URDF, '<link name="sp5"/>', '<link name="sp5x"/>',
                                     r"space_arm_7dof\.urdf: .*sp5"),
}


def _edit(camp: Path, target: str, old: str | None, new: str) -> None:
    path = {TOML: camp, CSV: camp.parent / CSV, URDF: camp.parents[2] / "urdf" / URDF}[target]
    if old is None:
        path.write_text(new)
    else:
        replace_in(path, old, new)


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_input(command: str, case: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    target, old, new, needle = CASES[case]
    _edit(campaign_copy, target, old, new)
    out = tmp_path / "out"
    out.mkdir()
    (out / "previous.txt").write_text("an earlier run")
    code = main(COMMANDS[command](campaign_copy, out))
    _, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(needle, lines[0]), lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["previous.txt"]
    assert (out / "previous.txt").read_text() == "an earlier run"


@pytest.mark.parametrize("command", sorted(set(COMMANDS) - {"model"}))
def test_unwritable_output(command: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    code = main(COMMANDS[command](campaign_copy, blocker / "out"))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "a_file" in err
    assert blocker.read_text() == "in the way"


REFERENCE_CASES = {
    "missing column": (lambda lines: [",".join(ln.split(",")[:-1]) for ln in lines], r"missing column 'up_za5_m'"),
    "reordered columns": (lambda lines: [lines[0].replace("sp3_x_m,sp3_y_m", "sp3_y_m,sp3_x_m"), *lines[1:]],
                          r"column 15: 'sp3_x_m', got 'sp3_y_m'"),
    "non-uniform step": (lambda lines: [*lines[:20], "0.1901" + lines[20][lines[20].index(","):], *lines[21:]],
                         r"row 21, column 't_s'.*uniform time step"),
}


@pytest.mark.parametrize("case", sorted(REFERENCE_CASES))
def test_bad_reference_csv(case: str, tmp_path: Path, capsys) -> None:
    ref = tmp_path / "ref.csv"
    assert main(["reference", "-o", str(ref)]) == 0
    edit, needle = REFERENCE_CASES[case]
    lines = ref.read_text().splitlines()[:200]
    ref.write_text("\n".join(edit(lines)) + "\n")
    out = tmp_path / "check"
    from pipeline.campaign import default_campaign_path

    capsys.readouterr()
    code = main(["check", "--reference", str(ref), "--campaign", str(default_campaign_path()), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(needle, err), err
    assert not out.exists()
