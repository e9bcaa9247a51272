"""Properties over random inputs: f and k stay finite and in bounds, the closed form's offsets
achieve the margin it reports, and no keyframe CSV or campaign TOML, however broken, makes the
loaders fail with anything but our own error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.campaign import load_campaign
from gravcomp.pipeline.collision import Boundaries, boundaries, boundary, margins
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.feasibility import pointwise
from gravcomp.pipeline.keyframes import load_keyframes

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)


@settings(max_examples=200, deadline=None)
@given(dz=finite, rate=finite)
def test_f_and_k_are_finite_and_bounded(campaign, dz: float, rate: float) -> None:
    rig = campaign.rig
    b = boundaries(np.array([[0.0, dz, 0.0]]), np.array([[0.0, rate, 0.0]]), rig)
    k_max = rig.avoid_speed_max_m_s / rig.close_speed_min_m_s
    for k, f in ((b.k31[0], b.f31[0]), (b.k53[0], b.f53[0])):
        assert math.isfinite(k) and 1.0 <= k <= k_max
        assert math.isfinite(f) and 0.0 <= f <= rig.collision_distance_m
    # f never lies below the triangular boundary G − k|z| for β ≤ 2.45 (the paper's envelope)
    assert boundary(np.array([dz]), b.k31[:1], rig)[0] >= rig.collision_distance_m - b.k31[0] * abs(dz) - 1e-12


@settings(max_examples=200, deadline=None)
@given(xc=st.lists(st.floats(-5, 5), min_size=3, max_size=3), f=st.lists(st.floats(0, 1), min_size=2, max_size=2),
       travel=st.floats(0.01, 1.0))
def test_closed_form_margin_is_achieved_by_its_offsets(xc, f, travel) -> None:
    x = np.array([xc])
    b = Boundaries(*(np.zeros(1),) * 6, f31=np.array([f[0]]), f53=np.array([f[1]]))
    best = pointwise(x, b, travel).best_margin_m[0]
    xb = np.array([[travel, 0.0, -travel]])
    achieved = margins(x - xb, xb, b.f31, b.f53).min()
    assert abs(achieved - best) <= 1e-12


CELL = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6),
                 st.integers(-1000, 1000).map(str))
HEADER = st.lists(st.one_of(st.sampled_from(["duration_s", "duration_ms", "j1_deg", "j2_rad", "j3_deg", "base_x_mm",
                                             "base_yaw_deg", "j1_grad", "q1", "", "base_z_m"]), st.text(max_size=8)),
                  max_size=8)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=HEADER, rows=st.lists(st.lists(CELL, max_size=8), max_size=5))
def test_random_keyframe_csv_never_crashes_the_loader(tmp_path: Path, header, rows) -> None:
    path = tmp_path / "k.csv"
    text = "\n".join([",".join(header)] + [",".join(r) for r in rows])
    path.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    try:
        kf = load_keyframes(path, ["revolute"] * 3, (np.full(3, -4.0), np.full(3, 4.0)))
    except InputError:
        return
    assert np.all(np.isfinite(kf.q)) and np.all(kf.durations_s[1:] > 0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_campaign_toml_never_crashes_the_loader(campaign_copy: Path, data) -> None:
    original = campaign_copy.read_text()
    text = original
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(text)))
        cut = data.draw(st.integers(0, 12))
        insert = data.draw(st.one_of(st.text(max_size=10), st.sampled_from(
            ["=", "[", "]", '"', "-1", "1e400", "true", "[[interfaces]]", "\n", "nan", "inf", "0", "[rig]"])))
        text = text[:at] + insert + text[at + cut:]
    campaign_copy.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    try:
        load_campaign(campaign_copy)
    except InputError:
        pass
    finally:
        campaign_copy.write_text(original)
