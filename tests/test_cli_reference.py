"""``gravcomp reference`` end to end on real files, and every bad input it must refuse."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from gravcomp.cli import main
from gravcomp.pipeline.reference import load_reference
from tests.conftest import panda_urdf, replace_in


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_reference_on_the_default_campaign(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ref.csv"
    code, stdout, err = run(["reference", "-o", str(out)], capsys)
    assert code == 0, err
    assert len(out.read_text().splitlines()) == 33_202  # header + 33,201 samples
    assert (tmp_path / "ref.meta.json").is_file()
    assert "332.00 s, 33201 samples" in stdout and "sp5 x [" in stdout and "mm/s" in stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.csv", "ref.meta.json"]


PANDA_CAMPAIGN = """
[campaign]
name = "panda"
urdf = "{urdf}"
keyframes = "keyframes.csv"
joints = ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4", "panda_joint5",
          "panda_joint6", "panda_joint7"]

[[interfaces]]
unit = 1
link = "panda_link3"
offset_m = [0.0, 0.0, 0.1]

[[interfaces]]
unit = 3
link = "panda_link5"
offset_m = [0.0, 0.05, -0.1]

[[interfaces]]
unit = 5
link = "panda_hand"

[mount]
y_m = 1.5
yaw_rad = 0.5

[rig]
period_s = 0.01
delay_s = 0.02
collision_distance_m = 0.3
shape_factor = 2.0
avoid_speed_max_m_s = 0.5
close_speed_min_m_s = 0.001
slider_travel_m = 0.3

[rig.beam]
travel_min_m = -2.0
travel_max_m = 2.0
speed_max_m_s = 1.0
accel_max_m_s2 = 2.0

[rig.slider]
travel_min_m = -2.0
travel_max_m = 2.0
speed_max_m_s = 1.0
accel_max_m_s2 = 2.0

[rig.winch]
speed_max_m_s = 0.5
accel_max_m_s2 = 1.0
"""

PANDA_KEYFRAMES = """duration_s,j1_deg,j2_deg,j3_deg,j4_deg,j5_deg,j6_deg,j7_deg,base_x_mm
0,0,0,0,-90,0,90,0,0
3,45,-30,20,-120,30,120,45,200
2.5,-30,20,-10,-60,-40,80,-20,-100
"""


@pytest.mark.parametrize("retime", ["keyframes", "toppra"])
def test_reference_on_a_panda_from_example_robot_data(tmp_path: Path, capsys, retime: str) -> None:
    camp = tmp_path / "panda.toml"
    camp.write_text(PANDA_CAMPAIGN.format(urdf=panda_urdf().as_posix()))
    (tmp_path / "keyframes.csv").write_text(PANDA_KEYFRAMES)
    out = tmp_path / "out" / "panda_ref.csv"
    code, stdout, err = run(["reference", str(camp), "-o", str(out), "--retime", retime], capsys)
    assert code == 0, err
    ref = load_reference(out, 0.02)
    assert ref.q.shape[1] == 7
    assert np.all(ref.position[:, :, 1] > 0.5)  # hung under a rig 1.5 m up, arm below it
    if retime == "keyframes":
        assert ref.samples == 551
    assert f"({retime})" in stdout


def test_a_robot_of_example_robot_data_by_name(tmp_path: Path, capsys) -> None:
    """``robot = "panda"`` is example-robot-data's panda.urdf: the same reference as its path gives;
    a misspelt name, or both keys, is one line naming the key (and the nearest name)."""
    (tmp_path / "keyframes.csv").write_text(TURNING_KEYFRAMES)
    by_path = PANDA_CAMPAIGN.format(urdf=panda_urdf().as_posix())
    refs = []
    for name, text in (("path", by_path), ("name", by_path.replace(f'urdf = "{panda_urdf().as_posix()}"',
                                                                    'robot = "panda"'))):
        camp = tmp_path / f"{name}.toml"
        camp.write_text(text)
        assert run(["reference", str(camp), "-o", str(tmp_path / f"{name}.csv")], capsys)[0] == 0
        refs.append(load_reference(tmp_path / f"{name}.csv", 0.02))
    assert 'robot = "panda"' in (tmp_path / "name.toml").read_text()
    np.testing.assert_array_equal(refs[0].position, refs[1].position)
    for text, expected in ((by_path.replace(f'urdf = "{panda_urdf().as_posix()}"', 'robot = "pandaa"'),
                            r"campaign\.robot: a robot of example-robot-data \(a URDF's name such as panda, ur5, "
                            r"kinova\), got 'pandaa'; did you mean panda\?$"),
                           (by_path.replace("[campaign]", '[campaign]\nrobot = "panda"'),
                            r"campaign\.robot: either robot or urdf, not both$")):
        camp = tmp_path / "bad.toml"
        camp.write_text(text)
        code, _, err = run(["reference", str(camp), "-o", str(tmp_path / "bad.csv")], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(expected, err.strip()), err
        assert not (tmp_path / "bad.csv").exists()


TURNING_KEYFRAMES = """duration_s,j1_deg,j2_deg,j3_deg,j4_deg,j5_deg,j6_deg,j7_deg,base_x_mm
0,0,0,0,-90,0,90,0,0
4,60,0,0,-90,0,90,0,100
4,-60,0,0,-90,0,90,0,0
"""
"""The Panda turning on its joint1 alone (its URDF z axis), the rest of it still."""


@pytest.mark.parametrize("up_axis", [None, "z"])
def test_a_ros_arm_is_mounted_upright_or_its_rise_and_fall_is_named(tmp_path: Path, capsys,
                                                                    up_axis: str | None) -> None:
    """A ROS arm is z up, frame A y up: mounted as written, the Panda lies on its side and its
    joint1 swings the hand up and down by 0.96 m, which the reference names in one warning (the key
    and the way out); with ``up_axis = "z"`` it stands upright, joint1 turns about A's vertical,
    the interfaces keep their heights and nothing is said."""
    text = PANDA_CAMPAIGN.format(urdf=panda_urdf().as_posix()).replace("y_m = 1.5", "y_m = 0.5")
    if up_axis is not None:
        text = text.replace("yaw_rad = 0.5", f'yaw_rad = 0.5\nup_axis = "{up_axis}"')
    camp = tmp_path / "panda.toml"
    camp.write_text(text)
    (tmp_path / "keyframes.csv").write_text(TURNING_KEYFRAMES)
    out = tmp_path / "ref.csv"
    code, _, err = run(["reference", str(camp), "-o", str(out)], capsys)
    assert code == 0, err
    rise = np.ptp(load_reference(out, 0.02).position[:, :, 1], axis=0)
    lines = err.strip().splitlines()
    if up_axis is None:
        assert rise.max() > 0.5
        assert len(lines) == 1 and re.fullmatch(
            r"gravcomp: warning: \S*panda\.toml: the interface of unit 5 \(panda_hand\) rises and falls by "
            r"\d\.\d{3} m \(y in frame A\), more than rig\.winch\.vertical_travel_max_m = 0\.2 m: the rig follows x "
            r"and z, the cable takes y; is the arm upright\? \(frame A is y up; a ROS arm is z up: \[mount\] "
            r'up_axis = "z"\)', lines[0]), lines
    else:
        assert rise.max() < 1e-9 and lines == []


@pytest.mark.parametrize("command", [None, "reference", "check", "place", "model", "rehearse", "sweep"])
def test_every_help_has_examples_and_exit_codes(command: str | None, capsys) -> None:
    """``--help``: examples and the exit codes at the end of every command's; the presets explained
    where a preset is chosen; ``check --campaign`` shown as CAMPAIGN."""
    with pytest.raises(SystemExit) as stop:
        main(["--help"] if command is None else [command, "--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert "examples:\n  gravcomp " in text and "exit codes: 0 success; 1 a check that did not pass" in text
    assert "2 bad input" in " ".join(text.split())
    if command in ("model", "rehearse"):
        assert "tracking-priority (the units track their interfaces first" in " ".join(text.split())
    if command == "check":
        assert "--campaign CAMPAIGN" in text and "CAMPAIGN_OPT" not in text


# --------------------------------------------------------------------------- bad input

BAD_CSV = {
    "missing column": (lambda t: t.replace("j4_deg", "j9_deg"), "j9_deg"),
    "column absent": (lambda t: "\n".join(",".join(r.split(",")[:4] + r.split(",")[5:])
                                          for r in t.splitlines()), "missing column j4"),
    "unknown unit": (lambda t: t.replace("j3_deg", "j3_grad"), "unknown unit suffix 'grad'"),
    "wrong kind of unit": (lambda t: t.replace("base_x_mm", "base_x_deg"), "wrong kind of unit"),
    "nan": (lambda t: t.replace("40,-180,0,90,180", "40,-180,nan,90,180", 1), "row 3, column 'j2_deg'"),
    "non-numeric": (lambda t: t.replace("30,-180,0,90,114.98", "30,-180,0,ninety,114.98", 1),
                    "row 4, column 'j3_deg': expected|row 4, column 'j3_deg': a number"),
    "zero duration": (lambda t: t.replace("\n40,-180,0,90,180", "\n0,-180,0,90,180", 1),
                      "row 3, column 'duration_s': a positive duration"),
    "negative duration": (lambda t: t.replace("\n30,-180,0,90,114.98", "\n-30,-180,0,90,114.98", 1),
                          "row 4, column 'duration_s': a positive duration"),
    "empty": (lambda t: "", "empty file"),
    "beyond joint limit": (lambda t: t.replace("\n40,-180,0,90,180", "\n40,-310,0,90,180", 1),
                           "row 3, column 'j1_deg': joint joint1 within its URDF limits \\[-300, 300\\]"),
}


def _assert_refused(code: int, err: str, needle: str, out_dir: Path) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err


    assert re.search(needle, lines[0]), lines[0]
    leftovers = sorted(p.name for p in out_dir.iterdir()) if out_dir.exists() else []
    assert leftovers == [] or leftovers == ["previous.csv", "previous.meta.json"], leftovers


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_keyframe_csv(case: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    edit, needle = BAD_CSV[case]
    kf = campaign_copy.parent / "keyframes.csv"
    kf.write_text(edit(kf.read_text()))
    out_dir = tmp_path / "out"
    code, _, err = run(["reference", str(campaign_copy), "-o", str(out_dir / "ref.csv")], capsys)
    _assert_refused(code, err, needle, out_dir)
    assert "keyframes.csv" in err


BAD_TOML = {
    "unknown key": ('slider_travel_m = 0.7', 'slider_travel_m = 0.7\nslider_travle_m = 0.7',
                    r"rig\.slider_travle_m: unknown key"),
    "wrong type": ('period_s = 0.01', 'period_s = "0.01"', r"rig\.period_s: a number, got '0.01'"),
    "missing path": ('keyframes = "keyframes.csv"', 'keyframes = "nowhere.csv"',
                     r"campaign\.keyframes: an existing file"),
    "syntax": ('[rig.beam]', '[rig.beam', "not valid TOML"),
    "negative": ('accel_max_m_s2 = 1.0', 'accel_max_m_s2 = -1.0', r"rig\.beam\.accel_max_m_s2"),
    "missing key": ('collision_distance_m = 1.0', '', r"rig\.collision_distance_m: missing"),
    "delay not whole periods": ('delay_s = 0.01', 'delay_s = 0.015', r"rig\.delay_s: a whole number"),
    "min above max": ('travel_min_m = -6.0', 'travel_min_m = 7.0', r"rig\.beam\.travel_min_m"),
    "interface link": ('link = "sp3"', 'link = "sp4"', "link 'sp4'"),
    "duplicate unit": ('unit = 3', 'unit = 1', r"interfaces: at least two interfaces of distinct units"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_bad_campaign_toml(case: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    old, new, needle = BAD_TOML[case]
    replace_in(campaign_copy, old, new)
    out_dir = tmp_path / "out"
    code, _, err = run(["reference", str(campaign_copy), "-o", str(out_dir / "ref.csv")], capsys)
    _assert_refused(code, err, needle, out_dir)


def test_bad_input_leaves_an_earlier_output_intact(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    out_dir = tmp_path / "out"
    out = out_dir / "previous.csv"
    assert run(["reference", str(campaign_copy), "-o", str(out)], capsys)[0] == 0
    before = out.read_bytes(), (out_dir / "previous.meta.json").read_bytes()
    replace_in(campaign_copy.parent / "keyframes.csv", "\n40,", "\n-40,")
    code, _, err = run(["reference", str(campaign_copy), "-o", str(out)], capsys)
    _assert_refused(code, err, "a positive duration", out_dir)
    assert (out.read_bytes(), (out_dir / "previous.meta.json").read_bytes()) == before


def test_unwritable_output_directory(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    code, _, err = run(["reference", "-o", str(blocker / "ref.csv")], capsys)
    assert code == 2 and "a_file" in err and len(err.strip().splitlines()) == 1
    assert blocker.read_text() == "not a directory"


def test_nonexistent_campaign(tmp_path: Path, capsys) -> None:
    code, _, err = run(["reference", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "r.csv")], capsys)
    assert code == 2 and "nope.toml: campaign file does not exist" in err
    assert list(tmp_path.iterdir()) == []


def test_bad_command_line(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["reference", "--retime", "fastest"])
    assert exc.value.code == 2
    assert "command line" in capsys.readouterr().err


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    from gravcomp.pipeline.errors import InputError

    with pytest.raises(InputError):
        main(["--debug", "reference", str(tmp_path / "nope.toml")])
