"""Every command refuses bad input the same way: exit 2, one line on stderr naming the file and
the row, column or key, no traceback, nothing written, an earlier output left as it was."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from gravcomp.cli import main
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
    "toml typo in a required key": (TOML, "period_s = 0.01", "periods_s = 0.01",
                                    r"rig\.period_s: missing \(required key; the table has the unknown key "
                                    r"'periods_s': did you mean 'period_s'\?\)$"),
    "toml yaw in degrees": (TOML, "yaw_rad = 0.3490658503988659", "yaw_rad = 20",
                            r"mount\.yaw_rad: an angle in radians within ±2π, got 20 \(degrees\?\)$"),
    "toml up axis": (TOML, "yaw_rad = 0.3490658503988659", 'yaw_rad = 0.3490658503988659\nup_axis = "x"',
                     r"mount\.up_axis: one of 'y', 'z', got 'x'$"),
    "toml travel in mm": (TOML, "slider_travel_m = 0.7", "slider_travel_m = 700",
                          r"rig\.slider_travel_m: a length of at most 100 m in metres, got 700 \(millimetres\?\)$"),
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
    # the adversarial pass of issue 10: sizes, non-finite settings, URDFs Pinocchio crashes on or misreads
    "toml delay 1e308": (TOML, "delay_s = 0.01                # tau", "delay_s = 1e308  #",
                         r"rig\.delay_s: a delay of at most 1\.0 s"),
    "toml period 1e-6": (TOML, "period_s = 0.01               # T", "period_s = 0.000001",
                         r"rig\.period_s: a period in \[0\.0001, 1\.0\] s"),
    "toml horizon 100000": (TOML, "horizon_steps = 10", "horizon_steps = 100000",
                            r"controller\.horizon_steps: an integer in \[1, 200\]"),
    "toml gridpoints 1e9": (TOML, "toppra_gridpoints = 4000", "toppra_gridpoints = 1000000000",
                            r"timing\.toppra_gridpoints: an integer in \[10, 100000\]"),
    "toml q_diag 1e308": (TOML, "q_diag = [0.1,", "q_diag = [1e308,", r"controller\.q_diag: 11 weights in"),
    "toml encoder 1e-320": (TOML, "encoder_resolution_m = 1e-6", "encoder_resolution_m = 1e-320",
                            r"plant\.encoder_resolution_m: 0 or a resolution in"),
    "toml noise 1e308": (TOML, "noise_std_m = 2e-6", "noise_std_m = 1e308",
                         r"plant\.noise_std_m: a standard deviation in \[0, 0\.01\] m"),
    "toml gain": (TOML, "gain = 1.0", "gain = 0.0", r"plant\.gain: a gain in \[0\.1, 10\.0\]"),
    "toml joint twice": (TOML, 'joints = ["joint1", "joint2",', 'joints = ["joint1", "joint1",',
                         r"campaign\.joints: each joint once, 'joint1' is listed twice"),
    "toml tension limits": (TOML, "tension_max_N = 1500.0", "tension_max_N = 10.0",
                            r"rig\.winch\.tension_max_N: a tension above tension_min_N"),
    "toml gravity": (TOML, "gravity_m_s2 = 9.81", "gravity_m_s2 = -9.81",
                     r"rig\.gravity_m_s2: a positive acceleration"),
    "toml supervisor floor": (TOML, "floor_m = 0.005", "floor_m = 0.05",
                              r"supervisor\.floor_m: a floor below the controller's clearance"),
    "csv duration below the period": (CSV, "\n40,-180", "\n0.000000001,-180",
                                      r"row 3, column 'duration_s': a positive duration of at least the control "
                                      r"period 0\.01 s"),
    "csv a million seconds": (CSV, "\n40,-180", "\n1000000,-180",
                              r"keyframes\.csv: column 'duration_s': a campaign of at most 10000 s"),
    "csv blank lines counted": (CSV, "\n30,-180,0,0,", "\n\n\n30,-180,NaN,0,",
                                r"keyframes\.csv: row 7, column 'j2_deg': a finite number"),
    "csv secret first line": (CSV, None, "root:$6$saltsaltsalt$" + "x" * 300 + ":19000:0:99999:7:::\n",
                              r"column 1 'root:\$6\$saltsaltsalt\$x{19}…': a name like"),
    "urdf loop": (URDF, "</robot>", '<joint name="loop" type="fixed"><parent link="link3"/><child link="link1"/>'
                  "</joint></robot>", r"joint 'loop': a tree of links: link 'link1' already has parent"),
    "urdf zero axis": (URDF, '<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>',
                       r"joint 'joint1': an <axis xyz> of three finite numbers with a direction"),
    "urdf mimic": (URDF, '<child link="link2"/>', '<child link="link2"/><mimic joint="joint1"/>',
                   r"joint 'joint2': no <mimic> of 'joint1' \(mimic joints are not honoured"),
    "urdf duplicate joint": (URDF, '<joint name="joint2"', '<joint name="joint1"',
                             r"joint 'joint1': a joint name used once"),
}


def _edit(camp: Path, target: str, old: str | None, new: str) -> None:
    path = {TOML: camp, CSV: camp.parent / CSV, URDF: camp.parents[2] / "urdf" / URDF}[target]
    if old is None:
        path.write_text(new)
    else:
        replace_in(path, old, new)


ARM_FREE = {"model"}
"""Commands that read neither the keyframes nor the URDF (``model`` reviews the rig's model and the
MPC, which the arm does not change: ``mpc/review.py``)."""


@pytest.mark.parametrize(("command", "case"), [(c, k) for c in sorted(COMMANDS) for k in sorted(CASES)
                                               if not (c in ARM_FREE and CASES[k][0] in (CSV, URDF))])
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


def test_model_reads_neither_the_keyframes_nor_the_urdf(campaign_copy: Path, capsys) -> None:
    """``gravcomp model`` on a campaign whose keyframes and URDF are unreadable prints the review of
    the intact campaign, to the character."""
    assert main(["model", str(campaign_copy), "--json"]) == 0
    intact = capsys.readouterr().out
    _edit(campaign_copy, CSV, None, "not, a, keyframe\n")
    _edit(campaign_copy, URDF, None, "<robot")
    assert main(["model", str(campaign_copy), "--json"]) == 0
    assert capsys.readouterr().out == intact


@pytest.mark.parametrize("command", ["reference", "place"])
def test_a_file_output_onto_a_directory_is_refused(command: str, campaign_copy: Path, tmp_path: Path,
                                                   capsys) -> None:
    """A file output named like an existing folder: exit 2, one line, the folder and what it holds
    left as they were, before any work (``place --write`` used to move the folder aside and delete
    it)."""
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "keep.txt").write_text("an earlier run")
    argv = {"reference": ["reference", str(campaign_copy), "-o", str(folder)],
            "place": ["place", str(campaign_copy), "--yaw-steps", "2", "--grid", "1", "--write", str(folder)]}[command]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    option = {"reference": "-o", "place": "--write"}[command]
    assert err == [f"gravcomp: error: command line: {option}: a file to write, {folder} is a directory"], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["examples", "out", "urdf"]
    assert [p.name for p in folder.iterdir()] == ["keep.txt"] and (folder / "keep.txt").read_text() == "an earlier run"


def test_keyframes_faster_than_the_urdf_allows_are_named(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    """Keyframes timing does not respect the URDF's joint velocity limits: joint1's 180° in 20 s
    instead of 40 peaks at 15/8 · 9 = 16.9 °/s against its 10 °/s (0.1745 rad/s); the reference is
    written, with one warning naming the rows, the joint and the way out."""
    _edit(campaign_copy, CSV, "\n40,-180,0,90,180", "\n20,-180,0,90,180")
    out = tmp_path / "ref.csv"
    assert main(["reference", str(campaign_copy), "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and out.is_file(), err
    assert re.fullmatch(r"gravcomp: warning: \S*keyframes\.csv: rows 2–3: joint joint1 moves at 16\.9 deg/s against "
                        r"its URDF limit 10 deg/s \(1\.69×\) at 10\.00 s: lengthen the segment or retime with "
                        r"--retime toppra", err[0]), err[0]


@pytest.mark.parametrize("command", ["reference", "check", "rehearse"])
def test_drums_below_the_arm_are_refused(command: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    """A winch height at or below an interface (known only once the reference is computed; `place`
    plans no tensions and does not ask): one line naming the key, exit 2, nothing written."""
    _edit(campaign_copy, TOML, "height_m = 3.0", "height_m = -1.0")
    out = tmp_path / "out"
    out.mkdir()
    assert main(COMMANDS[command](campaign_copy, out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(r"rig\.winch\.height_m: the drums above every interface \(the highest is at "
                                       r"y = 0\.000 m", err[0]), err
    assert list(out.iterdir()) == []


def test_toppra_refuses_a_zero_velocity_limit(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    replace_in(campaign_copy, 'mode = "keyframes"', 'mode = "toppra"')
    replace_in(campaign_copy.parents[2] / "urdf" / URDF, 'velocity="0.1745"', 'velocity="0"')
    assert main(["reference", str(campaign_copy), "-o", str(tmp_path / "ref.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(r"joint 'joint1': a positive <limit velocity> for toppra timing", err[0]), err
    assert not (tmp_path / "ref.csv").exists()


def test_a_symlink_loop_as_a_path(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    loop = campaign_copy.parent / "loop.csv"
    loop.symlink_to(loop)
    replace_in(campaign_copy, 'keyframes = "keyframes.csv"', 'keyframes = "loop.csv"')
    assert main(["check", str(campaign_copy), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "campaign.keyframes" in err[0] and "Traceback" not in err[0], err


def test_a_fault_beyond_the_campaign(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    code = main(["rehearse", str(campaign_copy), "-o", str(tmp_path / "out"), "--fault", "stuck-axis@400:402"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert re.search(r"command line: fault stuck-axis: a window that starts within the campaign "
                     r"\(0 to 332 s\), got 400 s", err[0])
    assert not (tmp_path / "out").exists()


def test_place_refuses_a_span_that_is_not_a_number(capsys) -> None:
    assert main(["place", "--span-m", "nan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--span-m" in err[0] and "finite span" in err[0]


@pytest.mark.parametrize("command", sorted(set(COMMANDS) - {"model"}))
def test_unwritable_output(command: str, campaign_copy: Path, tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    code = main(COMMANDS[command](campaign_copy, blocker / "out"))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "a_file" in err
    assert blocker.read_text() == "in the way"


REFERENCE_CASES = {
    "missing column": (lambda lines: [",".join(ln.split(",")[:-1]) for ln in lines], r"missing column 'tension5_N'"),
    "missing feed-forward column": (lambda lines: [",".join(c for i, c in enumerate(ln.split(",")) if i != 37)
                                                   for ln in lines], r"missing column 'up_za5_m'"),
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
    from gravcomp.pipeline.campaign import default_campaign_path

    capsys.readouterr()
    code = main(["check", "--reference", str(ref), "--campaign", str(default_campaign_path()), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(needle, err), err
    assert not out.exists()


@pytest.mark.parametrize("target", [CSV, URDF, TOML])
def test_files_too_large_are_refused_before_they_are_read(target: str, campaign_copy: Path, tmp_path: Path,
                                                          capsys) -> None:
    path = {TOML: campaign_copy, CSV: campaign_copy.parent / CSV,
            URDF: campaign_copy.parents[2] / "urdf" / URDF}[target]
    with open(path, "ab") as fh:   # a sparse tail: the size is checked, never the bytes
        fh.truncate(65 * 1024**2)
    code = main(["check", str(campaign_copy), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and re.search(r"of at most \d+ MiB, got 65 MiB", err[0]), err
    assert target in err[0] and not (tmp_path / "out").exists()
