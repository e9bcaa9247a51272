"""The reference: x_P and u_P as the model notes define them, the CSV and its sidecar."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gravcomp.pipeline.campaign import load_campaign
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import sha256_file
from gravcomp.pipeline.reference import (
    Reference,
    build_reference,
    load_reference,
    meta_path,
    reference_columns,
    reference_meta,
    write_reference,
)
from tests.conftest import replace_in

CSV_REL_TOL = 1e-11
"""Round trip through the CSV's 12 significant digits [-]."""


def test_x_p_and_u_p_follow_the_model_notes(reference: Reference) -> None:
    tau = reference.delay_s
    x_p, u_p = reference.x_P, reference.u_P
    for i in range(3):  # units 1, 3, 5
        xc, zc = reference.position[:, i, 0], reference.position[:, i, 2]
        vx, vz = reference.velocity[:, i, 0], reference.velocity[:, i, 2]
        np.testing.assert_array_equal(x_p[:, 2 * i], xc)
        np.testing.assert_array_equal(x_p[:, 2 * i + 1], zc)
        np.testing.assert_allclose(u_p[:, 3 * i], xc + tau * vx, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(u_p[:, 3 * i + 1], 0.0)
        np.testing.assert_allclose(u_p[:, 3 * i + 2], zc + tau * vz, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(x_p[:, 6:], 0.0)


def test_default_campaign_reference_shape(reference: Reference) -> None:
    assert reference.samples == 33_201
    assert reference.duration_s == pytest.approx(332.0)
    # the default arm is planar in the horizontal plane: interfaces stay at the mount height
    np.testing.assert_allclose(reference.position[:, :, 1], 0.0, atol=1e-12)
    # base yaw includes the 20° mount yaw
    assert reference.base[0, 2] == pytest.approx(math.radians(20))
    assert reference.base[-1, 2] == pytest.approx(math.radians(20 - 180))


def test_csv_round_trip_and_sidecar(tmp_path: Path, reference: Reference, campaign) -> None:
    out = tmp_path / "ref.csv"
    write_reference(reference, out, reference_meta(reference, campaign))
    header = out.read_text().splitlines()[0].split(",")
    assert header == reference_columns(7, tensions=True)
    assert header[-12:-3] == [f"up_{a}{u}_m" for a in ("xa", "xb", "za") for u in (1, 3, 5)]
    assert header[-3:] == ["tension1_N", "tension3_N", "tension5_N"]
    back = load_reference(out, campaign.rig.delay_s)
    np.testing.assert_allclose(back.tension_N, reference.tension_N, rtol=CSV_REL_TOL)
    np.testing.assert_allclose(back.position, reference.position, rtol=CSV_REL_TOL, atol=1e-12)
    np.testing.assert_allclose(back.velocity, reference.velocity, rtol=CSV_REL_TOL, atol=1e-12)
    np.testing.assert_allclose(back.u_P, reference.u_P, rtol=CSV_REL_TOL, atol=1e-12)
    assert back.period_s == campaign.rig.period_s
    meta = json.loads(meta_path(out).read_text())
    assert meta["campaign_sha256"] == sha256_file(campaign.path)
    assert meta["urdf_sha256"] == sha256_file(campaign.urdf_path)
    assert meta["samples"] == 33_201 and meta["timing_mode"] == "keyframes"
    assert meta["period_s"] == 0.01 and meta["delay_s"] == 0.01
    assert "pin" in meta["versions"]


def test_si_keyframes_give_the_same_reference(campaign_copy: Path, reference: Reference) -> None:
    kf = campaign_copy.parent / "keyframes.csv"
    rows = [line.split(",") for line in kf.read_text().splitlines()]
    header = ["duration_s", *[f"j{i}_rad" for i in range(1, 8)], "base_x_m", "base_z_m", "base_yaw_rad"]
    body = []
    for row in rows[1:]:
        v = [float(x) for x in row]
        body.append([v[0], *[math.radians(a) for a in v[1:8]], v[8] / 1e3, v[9] / 1e3, math.radians(v[10])])
    kf.write_text("\n".join([",".join(header)] + [",".join(repr(x) for x in r) for r in body]) + "\n")
    si = build_reference(load_campaign(campaign_copy))
    np.testing.assert_allclose(si.position, reference.position, atol=1e-12)
    np.testing.assert_allclose(si.velocity, reference.velocity, atol=1e-12)


def _write_ref(tmp_path: Path, reference: Reference, campaign) -> Path:
    out = tmp_path / "ref.csv"
    short = Reference(t_s=reference.t_s[:50], q=reference.q[:50], base=reference.base[:50],
                      position=reference.position[:50], velocity=reference.velocity[:50],
                      period_s=reference.period_s, delay_s=reference.delay_s, mode=reference.mode)
    write_reference(short, out, reference_meta(short, campaign))
    return out


def test_reference_with_reordered_columns_is_rejected(tmp_path: Path, reference, campaign) -> None:
    out = _write_ref(tmp_path, reference, campaign)
    replace_in(out, "sp1_x_m,sp1_y_m", "sp1_y_m,sp1_x_m")
    with pytest.raises(InputError, match=r"column 12: 'sp1_x_m', got 'sp1_y_m'"):
        load_reference(out, 0.01)


def test_reference_with_missing_column_is_rejected(tmp_path: Path, reference, campaign) -> None:
    out = _write_ref(tmp_path, reference, campaign)
    lines = [",".join(line.split(",")[:-1]) for line in out.read_text().splitlines()]
    out.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="header: missing column 'up_za5_m'"):
        load_reference(out, 0.01)


def test_reference_with_non_uniform_step_is_rejected(tmp_path: Path, reference, campaign) -> None:
    out = _write_ref(tmp_path, reference, campaign)
    lines = out.read_text().splitlines()
    cells = lines[11].split(",")
    cells[0] = "0.1005"
    lines[11] = ",".join(cells)
    out.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"row 12, column 't_s'.*uniform time step"):
        load_reference(out, 0.01)
