"""Placement: search the arm's mount pose under the rig (yaw, x, z) for the safest one.

The interfaces' positions in frame A are ``[mount_x + bx, mount_y, mount_z + bz] + RotY(mount_yaw) w``
with ``w = RotY(base_yaw) p_B(q)`` independent of the mount, so one Pinocchio sweep serves every
candidate: each is a rotation and a shift of the same arrays. Shifting x or z moves every
interface together and changes no margin, so margins and balance are computed once per yaw and
the x–z grid only decides the travel left to the beams and sliders. Any number of units: the
worst achievable margin is :meth:`gravcomp.pipeline.axes.UnitLayout.best_margin` per sample; the
balance deficit is the three units' (``max(0, |d53 − d31| − 2B)``, how far the balanced state is
out of reach) and 0 for other layouts, where it does not rank.

Candidates are ranked by the worst achievable margin (at :data:`MARGIN_RESOLUTION_M`), then the
largest balance deficit (smaller first), then the travel left (larger first).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.collision import pair_boundaries
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import atomic_write_text
from gravcomp.pipeline.reference import campaign_keyframes, campaign_model, compute_reference
from gravcomp.pipeline.timing import quintic_motion, toppra_motion

MARGIN_RESOLUTION_M = 1e-3
"""Margins closer than this rank as equal, so the next criterion decides [m]."""


@dataclass(frozen=True)
class Candidate:
    """One mount pose and its figures.

    Attributes:
        yaw_rad, x_m, z_m: the mount pose in frame A.
        min_margin_m: worst best-achievable margin over the campaign [m].
        balance_deficit_m: largest balance deficit [m].
        travel_margin_m: least travel left to any beam or slider at the worst sample (beams
            counted with the full winch travel either way) [m]; negative = out of travel.
    """

    yaw_rad: float
    x_m: float
    z_m: float
    min_margin_m: float
    balance_deficit_m: float
    travel_margin_m: float

    def key(self) -> tuple[float, float, float]:
        return (-math.floor(self.min_margin_m / MARGIN_RESOLUTION_M), self.balance_deficit_m, -self.travel_margin_m)


@dataclass(frozen=True)
class PlacementSearch:
    """Result of :func:`search_placement`: every candidate, best first."""

    candidates: list[Candidate]
    yaw_steps: int
    grid: int
    span_m: float
    wall_time_s: float

    @property
    def best(self) -> Candidate:
        return self.candidates[0]


YAW_STEPS_MAX = 36_000
"""Most yaw angles searched (0.01° apart)."""
GRID_MAX = 101
"""Most x (and z) positions searched."""
SPAN_MAX_M = 100.0
"""Widest x and z span searched [m]."""


def search_placement(campaign: Campaign, yaw_steps: int = 360, grid: int = 5, span_m: float = 1.0,
                     progress: Callable[[int, int], None] | None = None,
                     where: tuple[str, str] = ("search_placement", "yaw_steps/grid/span_m")) -> PlacementSearch:
    """Evaluate ``yaw_steps`` yaws × ``grid × grid`` shifts of x and z around the campaign's mount.

    Yaws are ``2π k / yaw_steps``; x and z are ``mount ± span_m`` in ``grid`` steps. Out-of-range
    counts or span: InputError at ``where`` (the command passes its options).
    """
    if not (1 <= yaw_steps <= YAW_STEPS_MAX and 1 <= grid <= GRID_MAX and 0 <= span_m <= SPAN_MAX_M):
        raise InputError(*where, f"counts in [1, {YAW_STEPS_MAX}] and "
                         f"[1, {GRID_MAX}] and a finite span in [0, {SPAN_MAX_M}] m, got {yaw_steps}, {grid}, {span_m}")
    start = time.perf_counter()
    rig = campaign.rig
    zero = dataclasses.replace(campaign, mount=dataclasses.replace(campaign.mount, x_m=0.0, z_m=0.0, yaw_rad=0.0))
    model = campaign_model(zero)
    keyframes = campaign_keyframes(zero, model)
    if campaign.timing.mode == "toppra":
        motion = toppra_motion(keyframes, model, rig, campaign.timing)
    else:
        motion = quintic_motion(keyframes, rig.period_s)
    ref = compute_reference(model, motion, rig.period_s, rig.delay_s)
    base = np.column_stack([motion.base[:, 0], motion.base[:, 1]])       # bx, bz
    base_rate = np.column_stack([motion.based[:, 0], motion.based[:, 1]])
    wx = ref.position[:, :, 0] - base[:, [0]]
    wz = ref.position[:, :, 2] - base[:, [1]]
    wvx = ref.velocity[:, :, 0] - base_rate[:, [0]]
    wvz = ref.velocity[:, :, 2] - base_rate[:, [1]]
    B = rig.slider_travel_m
    layout = campaign.layout
    shifts = np.linspace(-span_m, span_m, grid) if grid > 1 else np.zeros(1)
    candidates = []
    for k in range(yaw_steps):
        yaw = 2.0 * math.pi * k / yaw_steps
        c, s = math.cos(yaw), math.sin(yaw)
        xc = base[:, [0]] + c * wx + s * wz
        zc = base[:, [1]] - s * wx + c * wz
        vz = base_rate[:, [1]] - s * wvx + c * wvz
        f = pair_boundaries(zc, vz, rig)
        worst = float(layout.best_margin(xc, f, B).min())
        if layout.n_units == 3:
            d = layout.gaps(xc, f)
            deficit = float(np.maximum(0.0, np.abs(d[:, 1] - d[:, 0]) - 2.0 * B).max())
        else:
            deficit = 0.0
        x_lo, x_hi, z_lo, z_hi = xc.min() - B, xc.max() + B, zc.min(), zc.max()
        for dx in shifts:
            for dz in shifts:
                mx, mz = campaign.mount.x_m + dx, campaign.mount.z_m + dz
                travel = min(rig.beam.travel_max_m - (x_hi + mx), (x_lo + mx) - rig.beam.travel_min_m,
                             rig.slider.travel_max_m - (z_hi + mz), (z_lo + mz) - rig.slider.travel_min_m)
                candidates.append(Candidate(yaw, float(mx), float(mz), worst, deficit, float(travel)))
        if progress is not None:
            progress(k + 1, yaw_steps)
    candidates.sort(key=Candidate.key)
    return PlacementSearch(candidates, yaw_steps, grid, span_m, time.perf_counter() - start)


def _relative(path: Path, to_dir: Path) -> str:
    return Path(os.path.relpath(path, to_dir)).as_posix()


def write_placed_campaign(campaign: Campaign, candidate: Candidate, out: Path) -> None:
    """A copy of the campaign file with the candidate's mount, paths rewritten for ``out``'s folder."""
    text = campaign.path.read_text(encoding="utf-8")
    out_dir = out.resolve().parent
    yaw_deg = math.degrees(candidate.yaw_rad)
    mount = (f"[mount]\nx_m = {candidate.x_m!r}\ny_m = {campaign.mount.y_m!r}\nz_m = {candidate.z_m!r}\n"
             f"yaw_rad = {candidate.yaw_rad!r}  # {yaw_deg:.1f} deg, chosen by gravcomp place\n"
             + "".join(f"{key} = {value!r}\n" for key, value, default in (
                 ("roll_rad", campaign.mount.roll_rad, 0.0), ("pitch_rad", campaign.mount.pitch_rad, 0.0))
                 if value != default)
             + (f'up_axis = "{campaign.mount.up_axis}"\n' if campaign.mount.up_axis != "y" else ""))
    section = re.compile(r"^\[mount\][^\[]*", re.MULTILINE)
    text = section.sub(lambda _: mount + "\n", text, count=1) if section.search(text) else text + "\n" + mount
    for key, path in (("urdf", campaign.urdf_path), ("keyframes", campaign.keyframes_path)):
        text = re.sub(rf'^{key}\s*=\s*".*"', f'{key} = "{_relative(path, out_dir)}"', text, count=1, flags=re.MULTILINE)
    atomic_write_text(out, text)
