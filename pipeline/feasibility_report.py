"""The feasibility report: ``report.md`` for people, ``report.json`` for programs, PNG figures.

``report.json`` schema (SI units; every key always present):

- ``schema``: ``"gravcomp.feasibility/1"``; ``feasible`` (bool);
- ``min_margin_m``: the campaign's minimum over samples of the best achievable worst margin (over
  the winch offsets within slider travel); ``min_margin_t_s``, ``min_margin_constraint``
  (``"a1/b1"`` or ``"a2/b2"``, the limiting pair);
- ``schedule_min_margin_m``: the smallest margin along the offset schedule;
- ``margins``: per constraint ``a1, a2, b1, b2`` → ``{schedule_min_m, schedule_p5_m,
  schedule_median_m, zero_offset_min_m, zero_offset_negative_share}``;
- ``windows``: list of ``{start_s, end_s, constraint, shortfall_m, excess, excess_unit}`` where the
  reference cannot be followed (empty when feasible);
- ``followed``: list of ``{coordinate, start_s, end_s, max_m, rejoined}`` where a unit's own motion
  breaks its beam's or slider's limits (windows ``xc3_speed`` …) and the rig follows it at its limits
  instead, ``max_m`` from it (:mod:`gravcomp.pipeline.followable`; the plan is along that; empty
  where the rig follows the reference as given);
- ``balance_deficit_max_m``, ``balance_windows`` (same fields, constraint ``"balance"``);
- ``zero_offset_windows``: where offsets held at zero would collide (same fields);
- ``crossings``: per pair ``31``/``53`` → ``{count, crossed_share}`` (units reordered in x);
- ``peak_speed_m_s``, ``peak_accel_m_s2``: per axis ``xa1 … xb5`` along the schedule;
- ``limits``: per axis → ``{travel_min_m, travel_max_m, speed_max_m_s, accel_max_m_s2}``;
- ``slider_travel_used_m``: per winch ``xb1, xb3, xb5``, the largest |offset|;
- ``schedule``: ``{found, free_units, rounds, rows, variables, iterations, solve_time_s}`` of the
  offsets the rig follows (the plan's QP when there is a plan);
- ``clearance_m``: the margin FEASIBLE asks of every sample (the controller's clearance);
- ``plan``: null when the limits admit no plan, else ``{min_margin_m, margin_share_95,
  balance_max_m, balance_std_m, travel_used_m (per winch), wall_time_s, knot_step_s,
  shortfall_windows: [{start_s, end_s, shortfall_m}]}`` (:mod:`gravcomp.pipeline.plan`);
- ``balance_bound_m``: the least max(|s10|, |s11|) any schedule can hold within the winch limits
  (null without a plan);
- ``gravity``: the gravity-compensation section (:mod:`gravcomp.pipeline.gravity_report`), null
  with ``gravity_unavailable`` (why) when the URDF has no inertias; ``feasible`` is false too
  where a tension leaves its limits (``gravity.windows``), ``collision_feasible`` the collision
  check's alone;
- ``samples``, ``duration_s``, ``period_s``; ``campaign``, ``campaign_sha256``, ``urdf``,
  ``urdf_sha256``, ``reference`` (the reference CSV, or ``null`` when computed), ``reference_sha256``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.pipeline import gravity_report
from gravcomp.pipeline.axes import AXIS_NAMES, MARGINS, UNITS
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.collision import Boundaries, boundaries
from gravcomp.pipeline.envelope import envelope, path_envelope
from gravcomp.pipeline.feasibility import Feasibility, Window
from gravcomp.pipeline.files import given_images, json_text, pngs, sha256_file, write_outputs
from gravcomp.pipeline.followable import departures_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from gravcomp.pipeline.reference import Reference
    from gravcomp.pipeline.tension import TensionPlan

SCHEMA = "gravcomp.feasibility/1"

PEAK_TOL = 1e-9
"""A peak counts as beyond its limit when above it by more than this share of it [-] (the
per-period differences of a schedule at its limit round to it)."""
FIGURES = ("margins.png", "topview.png", "boundaries.png", "schedule.png")
"""The collision check's figures (the gravity section adds :data:`GRAVITY_FIGURES` when available)."""

REPORT_DPI = 110
"""The check reports' figures are drawn at this resolution [dpi] (the N-unit report's too)."""

REFERENCE_FIGURES = ("topview.png", "boundaries.png")
"""Those of :data:`FIGURES` that do not depend on the plan (:func:`early_pngs` draws them ahead)."""

CAPTIONS = {
    "margins.png": "The four collision margins along the plan, against the best any offsets allow per sample (black) "
                   "and the plan's target (dashed); shaded where the reference cannot be followed (red) or the "
                   "balanced state is out of reach (orange). Look for the plan's curves touching the black one: "
                   "there the plan holds all the rig allows.",
    "topview.png": "The interfaces' paths seen from above (frame A); an x marks where two neighbouring interfaces "
                   "cross in x, where the beams must make room.",
    "boundaries.png": "f, the least x distance two neighbouring beams must keep at their sliders' heights (top), "
                      "and the z distances that set it (bottom): f rises where the units are at the same height.",
    "schedule.png": "The plan: each winch offset within its ±travel (red lines, top) and the beams' x that results "
                    "(bottom). Look for offsets at their travel: there the plan has used all the room it has.",
}
"""What to look at in each figure (the rehearsal's report.html shows them as captions)."""

GRAVITY_FIGURES = gravity_report.FIGURES


def _crossings(xc: np.ndarray) -> dict[str, dict]:
    out = {}
    for name, (i, j) in (("31", (0, 1)), ("53", (1, 2))):
        crossed = xc[:, i] > xc[:, j]
        out[name] = {"count": int(np.count_nonzero(np.diff(crossed.astype(np.int8)))),
                     "crossed_share": float(crossed.mean())}
    return out


def report_dict(result: Feasibility, campaign: Campaign, reference_path: Path | None = None) -> dict:
    """The ``report.json`` content (schema in the module docstring)."""
    sched = result.schedule.margins
    zero = result.point.zero_offset_margins_m
    margins = {}
    for j, name in enumerate(MARGINS):
        margins[name] = {"schedule_min_m": float(sched[:, j].min()),
                         "schedule_p5_m": float(np.percentile(sched[:, j], 5)),
                         "schedule_median_m": float(np.median(sched[:, j])),
                         "zero_offset_min_m": float(zero[:, j].min()),
                         "zero_offset_negative_share": float((zero[:, j] < 0).mean())}
    s = result.schedule
    p = result.plan
    plan = None if p is None else {
        "min_margin_m": p.min_margin_m, "margin_share_95": p.margin_share_95, "balance_max_m": p.balance_max_m,
        "balance_std_m": p.balance_std_m, "travel_used_m": p.travel_used_m, "wall_time_s": p.wall_time_s,
        "knot_step_s": p.knot_step_s,
        "shortfall_windows": [{"start_s": w.start_s, "end_s": w.end_s, "shortfall_m": w.shortfall_m}
                              for w in p.shortfall_windows]}
    return {
        "schema": SCHEMA,
        "feasible": result.feasible and result.gravity_feasible,
        "collision_feasible": result.feasible,
        "min_margin_m": result.min_margin_m,
        "min_margin_t_s": float(result.t_s[result.min_margin_index]),
        "min_margin_constraint": result.min_margin_constraint,
        "schedule_min_margin_m": result.schedule_min_margin_m,
        "margins": margins,
        "windows": [w.as_dict() for w in result.windows],
        "followed": departures_of(result.followed),
        "balance_deficit_max_m": float(result.point.balance_deficit_m.max()),
        "balance_windows": [w.as_dict() for w in result.balance_windows],
        "zero_offset_windows": [w.as_dict() for w in result.zero_offset_windows],
        "crossings": _crossings(result.xc),
        "peak_speed_m_s": result.peak_speed_m_s,
        "peak_accel_m_s2": result.peak_accel_m_s2,
        "limits": {a: asdict(lim) for a, lim in result.limits.items()},
        "slider_travel_used_m": result.travel_used_m,
        "schedule": {"found": s.found, "free_units": [UNITS[u] for u in s.free_units], "rounds": s.rounds,
                     "rows": s.rows, "variables": s.variables, "iterations": s.iterations,
                     "solve_time_s": s.solve_time_s},
        "clearance_m": result.clearance_m,
        "plan": plan,
        "balance_bound_m": None if p is None else p.balance_bound_m,
        "gravity": gravity_report.gravity_dict(result.gravity),
        "gravity_unavailable": None if result.gravity is not None else gravity_report.UNAVAILABLE,
        "start_t_s": float(result.t_s[0]),
        "start_spacing_m": {"31": float(result.xc[0, 1] - result.xc[0, 0]),
                            "53": float(result.xc[0, 2] - result.xc[0, 1])},
        "start_f_m": {"31": float(result.bounds.f31[0]), "53": float(result.bounds.f53[0])},
        "collision_distance_m": campaign.rig.collision_distance_m,
        "slider_travel_m": campaign.rig.slider_travel_m,
        "samples": len(result.t_s),
        "duration_s": float(result.t_s[-1] - result.t_s[0]),
        "period_s": float(result.t_s[1] - result.t_s[0]),
        "campaign": str(campaign.path),
        "campaign_sha256": campaign.sha256,
        "urdf": str(campaign.urdf_path),
        "urdf_sha256": sha256_file(campaign.urdf_path),
        "reference": str(reference_path) if reference_path else None,
        "reference_sha256": sha256_file(reference_path) if reference_path else None,
    }


def _mm(x: float) -> str:
    return f"{1e3 * x:.1f} mm"


PAIR_MEMBERS = {"a1/b1": ("a1", "b1"), "a2/b2": ("a2", "b2")}
"""The margins each pair window covers: a window of one of them inside the pair's is the same event."""

MARGIN_CONSTRAINTS = (*PAIR_MEMBERS, "a1", "a2", "b1", "b2")
"""The windows of a margin (no offsets avoid it, or the schedule could not keep it)."""

PER_S = {"m": ("mm", "short by"), "m/s": ("mm/s", "over by"), "m/s^2": ("mm/s²", "over by")}
"""How a window's size is shown: its unit in the report and the word before it."""


def merged_windows(windows: list[Window]) -> list[Window]:
    """Each event once: a window of a1, b1 (a2, b2) that overlaps one of the pair ``a1/b1``
    (``a2/b2``) is merged into it (the union of their times, the larger shortfall)."""
    pairs = [w for w in windows if w.constraint in PAIR_MEMBERS]
    out = []
    merged: dict[int, Window] = {id(w): w for w in pairs}
    for w in windows:
        if w.constraint in PAIR_MEMBERS:
            continue
        host = next((p for p in pairs if w.constraint in PAIR_MEMBERS[p.constraint]
                     and w.start_s <= p.end_s and p.start_s <= w.end_s), None)
        if host is None:
            out.append(w)
            continue
        h = merged[id(host)]
        merged[id(host)] = _union(h, w)
    joined: list[Window] = []   # then windows of one constraint that now overlap, joined
    for w in sorted([*merged.values(), *out], key=lambda w: (w.constraint, w.start_s)):
        if joined and joined[-1].constraint == w.constraint and w.start_s <= joined[-1].end_s:
            joined[-1] = _union(joined[-1], w)
        else:
            joined.append(w)
    return sorted(joined, key=lambda w: (w.start_s, w.constraint))


def _union(host: Window, w: Window) -> Window:
    """``host`` over both windows' times, with the larger shortfall and excess."""
    return Window(min(host.start_s, w.start_s), max(host.end_s, w.end_s), host.constraint,
                  max(host.shortfall_m, w.shortfall_m), max(host.excess, w.excess), host.excess_unit)


def window_size(w: Window) -> str:
    """How far a window misses its constraint, in its report unit: ``short by 132.1 mm``,
    ``over by 300.0 mm/s``."""
    unit, word = PER_S.get(w.excess_unit, (w.excess_unit, "by"))
    size = 1e3 * (w.shortfall_m if w.excess_unit == "m" else w.excess)
    return f"{word} {size:.1f} {unit}"


def _window_rows(windows: list[Window]) -> list[str]:
    rows = ["| from [s] | to [s] | constraint | by |", "|---|---|---|---|"]
    rows += [f"| {w.start_s:.2f} | {w.end_s:.2f} | {w.constraint} | {window_size(w)} |"
             for w in merged_windows(windows)]
    return rows


def hints(data: dict) -> list[str]:
    """What to try when the campaign is NOT FEASIBLE (none when it is)."""
    if data["feasible"] or not data["windows"]:
        return []
    out = []
    t0 = data["start_t_s"]
    margin_windows = [w for w in data["windows"] if w["constraint"] in MARGIN_CONSTRAINTS]
    first = min(margin_windows, key=lambda w: w["start_s"], default=None)
    if first is not None and first["start_s"] <= t0 + 0.5 * data["period_s"]:
        spacing = ", ".join(f"{k}: {1e3 * v:.0f} mm" for k, v in data["start_spacing_m"].items())
        need = ", ".join(f"f{k} {1e3 * v:.0f} mm" for k, v in data["start_f_m"].items())
        out.append(f"Not feasible from the first sample: the interfaces start {spacing} apart in x where the beams "
                   f"need {need} (the rig's collision distance G = {1e3 * data['collision_distance_m']:.0f} mm, "
                   f"less where the sliders' heights differ) with only ±{1e3 * data['slider_travel_m']:.0f} mm of "
                   "winch travel to make it up: check [rig] collision_distance_m against the arm's interface "
                   "spacing, or move the mount (`gravcomp place`).")
    constraints = {w["constraint"] for w in data["windows"]}
    if any(c.startswith("za") and c.endswith(("_speed", "_accel")) for c in constraints):   # _slider_windows
        out.append("The reference itself is faster than a slider allows: `--retime toppra` times the keyframes "
                   "within every limit.")
    for d in data["followed"]:
        rejoin = "rejoins it" if d["rejoined"] else "has not rejoined it by the end"
        out.append(f"{d['coordinate']} moves faster, or changes speed harder, than its beam allows from "
                   f"{d['start_s']:.2f} to {d['end_s']:.2f} s "
                   f"(a step or a jump in the reference): the rig follows it at its limits, up to "
                   f"{1e3 * d['max_m']:.1f} mm from it, and {rejoin}; the plan is along what the rig follows. "
                   "A jump the arm does not make is an error in the reference; `--retime toppra` times keyframes "
                   "within every limit.")
    if any(c in MARGIN_CONSTRAINTS for c in constraints):
        out.append("Where no offsets within the travel keep the clearance: `gravcomp place` searches the arm's "
                   "mount (yaw, x, z) for the largest worst margin; a longer rig.slider_travel_m or interfaces "
                   "further apart on the arm give the beams more room.")
    return out


def _over(peak: float, limit: float, unit: str) -> str:
    """The flag of a peak [SI] beyond its limit (either side of the rounding shown), in ``unit``
    (mm/s, mm/s²: the SI value × 1000)."""
    return f" **over by {1e3 * (peak - limit):.1f} {unit}**" if peak > limit * (1.0 + PEAK_TOL) else ""


def verdict_of(result: Feasibility, campaign: Campaign) -> str:
    """The check's verdict: the first line of its report."""
    return verdict_line(report_dict(result, campaign))


def verdict_line(data: dict) -> str:
    """The report's first line."""
    clear = _mm(data["clearance_m"])
    gravity = data["gravity"]
    if data["collision_feasible"] and not data["feasible"] and gravity is not None:
        return (f"NOT FEASIBLE: {len(gravity['windows'])} window(s) where a cable's tension leaves its limits "
                f"(at tension_max_N or faster than tension_rate_max_N_s); collisions: worst achievable margin "
                f"{_mm(data['min_margin_m'])} at {data['min_margin_t_s']:.2f} s, the plan keeps the clearance {clear}.")
    if data["feasible"]:
        plan = data["plan"]
        return (f"FEASIBLE: worst achievable margin {_mm(data['min_margin_m'])} at {data['min_margin_t_s']:.2f} s "
                f"({data['min_margin_constraint']}); the plan keeps every margin ≥ {_mm(plan['min_margin_m'])} "
                f"(clearance {clear}) within every axis limit, balance max {_mm(plan['balance_max_m'])} "
                f"(bound {_mm(data['balance_bound_m'])}).")
    events = len(merged_windows([Window(**w) for w in data["windows"]]))
    return (f"NOT FEASIBLE: {events} window(s) where the rig cannot keep the clearance {clear}; "
            f"worst achievable margin {_mm(data['min_margin_m'])} at {data['min_margin_t_s']:.2f} s "
            f"({data['min_margin_constraint']}).")


def report_markdown(data: dict) -> str:
    """``report.md`` from the ``report.json`` content."""
    lines = [verdict_line(data), ""]
    tips = hints(data)
    if tips:
        lines += ["What to try:", "", *[f"- {t}" for t in tips], ""]
    lines += ["# Feasibility report", ""]
    lines += [f"- campaign: `{data['campaign']}` (sha256 `{data['campaign_sha256']}`)",
              f"- URDF: `{data['urdf']}` (sha256 `{data['urdf_sha256']}`)"]
    if data["reference"]:
        lines.append(f"- reference: `{data['reference']}` (sha256 `{data['reference_sha256']}`)")
    lines += [f"- {data['samples']} samples over {data['duration_s']:.2f} s at T = {data['period_s']:g} s", ""]
    plan = data["plan"]
    lines += ["## The plan", ""]
    if plan is None:
        lines += ["No plan: the limits admit no schedule that keeps the clearance. The columns below are the "
                  "minimum-offset schedule that locates the windows.", ""]
    else:
        short = plan["shortfall_windows"]
        lines += [f"Margins first, then balance (`pipeline/plan.py`): worst margin along the plan "
                  f"{_mm(plan['min_margin_m'])} against {_mm(data['min_margin_m'])} achievable "
                  f"(≥ 95 % of min(m*, target) in {100 * plan['margin_share_95']:.1f} % of the samples); balance "
                  f"max {_mm(plan['balance_max_m'])}, std {_mm(plan['balance_std_m'])}, against the bound "
                  f"{_mm(data['balance_bound_m'])} that no schedule within the winch limits can beat; travel used "
                  + ", ".join(f"{k} {_mm(v)}" for k, v in plan["travel_used_m"].items())
                  + f"; {plan['wall_time_s']:.2f} s, knots every {plan['knot_step_s']:g} s.", "",
                  f"The margin target is missed in {len(short)} window(s)"
                  + (": " + ", ".join(f"{w['start_s']:.2f}–{w['end_s']:.2f} s (by {_mm(w['shortfall_m'])})"
                                      for w in short[:10]) if short else "") + ".", ""]
    lines += ["## Margins", "",
              f"Best achievable worst margin (offsets within travel): minimum {_mm(data['min_margin_m'])} at "
              f"{data['min_margin_t_s']:.2f} s, pair {data['min_margin_constraint']}. Along the plan: "
              f"minimum {_mm(data['schedule_min_margin_m'])}.", "",
              "| constraint | schedule min | schedule 5 % | schedule median | zero offsets min | "
              "zero offsets < 0 |", "|---|---|---|---|---|---|"]
    for name, m in data["margins"].items():
        lines.append(f"| {name} | {_mm(m['schedule_min_m'])} | {_mm(m['schedule_p5_m'])} | "
                     f"{_mm(m['schedule_median_m'])} | {_mm(m['zero_offset_min_m'])} | "
                     f"{100 * m['zero_offset_negative_share']:.1f} % |")
    zero = data["zero_offset_windows"]
    lines += ["", f"Offsets held at zero would collide in {len(zero)} window(s), "
              f"{sum(w['end_s'] - w['start_s'] for w in zero):.1f} s in all: avoidance is "
              f"{'needed' if zero else 'not needed'}.",
              "Crossings in x: " + ", ".join(f"pair {k}: {v['count']} crossing(s), crossed "
                                             f"{100 * v['crossed_share']:.1f} % of the time"
                                             for k, v in data["crossings"].items()) + ".", ""]
    lines += ["## Where the reference cannot be followed", ""]
    if data["windows"]:
        lines += _window_rows([Window(**w) for w in data["windows"]])
    else:
        lines.append("Nowhere.")
    lines += ["", "## Balance (a1 = a2, b1 = b2, xb3 = 0)", ""]
    if data["balance_windows"]:
        lines += [f"The balanced state is out of reach in {len(data['balance_windows'])} window(s), deficit up to "
                  f"{_mm(data['balance_deficit_max_m'])}. There the paper's weights give up tracking for "
                  f"balance (errors of the order of the deficit) unless tracking is made a constraint.", ""]
        lines += _window_rows([Window(**w) for w in data["balance_windows"]])
    else:
        lines.append("Reachable at every sample (largest deficit 0 mm).")
    lines += ["", "## Axes along the plan", "",
              "| axis | peak speed | limit | peak accel | limit | travel |", "|---|---|---|---|---|---|"]
    for a in AXIS_NAMES:
        lim = data["limits"][a]
        v, vmax = data["peak_speed_m_s"][a], lim["speed_max_m_s"]
        acc, amax = data["peak_accel_m_s2"][a], lim["accel_max_m_s2"]
        lines.append(f"| {a} | {1e3 * v:.0f} mm/s{_over(v, vmax, 'mm/s')} | {1e3 * vmax:.0f} mm/s | "
                     f"{1e3 * acc:.0f} mm/s²{_over(acc, amax, 'mm/s²')} | {1e3 * amax:.0f} mm/s² | "
                     f"[{1e3 * lim['travel_min_m']:.0f}, {1e3 * lim['travel_max_m']:.0f}] mm |")
    lines += ["", "Slider travel used: " + ", ".join(f"{k} {_mm(v)}" for k, v in data["slider_travel_used_m"].items())
              + ".", ""]
    lines += gravity_report.gravity_markdown(data["gravity"])
    s = data["schedule"]
    lines += [f"Schedule QP (Clarabel): {s['variables']} variables, {s['rows']} rows, {s['rounds']} round(s), "
              f"{s['iterations']} iterations, {s['solve_time_s']:.2f} s; free offsets: units "
              f"{', '.join(map(str, s['free_units']))}.", "",
              "Figures: " + ", ".join(f"`{f}`" for f in FIGURES + (GRAVITY_FIGURES if data["gravity"] else ())) + "."]
    return "\n".join(lines) + "\n"


def _shade(ax, windows: list[Window], color: str, label: str) -> None:
    for k, w in enumerate(windows):
        ax.axvspan(w.start_s, w.end_s, color=color, alpha=0.25, lw=0, label=label if k == 0 else None)


def _plan_figures(result: Feasibility) -> dict[str, Figure]:
    """``margins.png`` and ``schedule.png``: the plan's margins against m* and its offsets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.t_s
    figs: dict[str, Figure] = {}
    fig, ax = plt.subplots(figsize=(11, 5))
    drawn: list[tuple[np.ndarray, list[str]]] = []   # a margin equal to one drawn is named with it
    for j, name in enumerate(MARGINS):
        curve = result.schedule.margins[:, j]
        same = next((names for c, names in drawn if np.allclose(c, curve, rtol=0, atol=1e-9)), None)
        if same is not None:
            same.append(name)
        else:
            drawn.append((curve, [name]))
    for j, (curve, names) in enumerate(drawn):
        ax.plot(*envelope(t, 1e3 * curve), lw=0.8, color=f"C{j}", label=" = ".join(names) + " (plan)")
    ax.plot(*envelope(t, 1e3 * result.point.best_margin_m), "k", lw=1.2, label="best achievable m*")
    if result.plan is not None:
        ax.plot(*envelope(t, 1e3 * result.plan.target_m), "k--", lw=0.8, label="plan target")
    ax.plot(*envelope(t, 1e3 * result.point.zero_offset_margins_m.min(axis=1)), color="0.6", lw=0.6,
            label="zero offsets (min)")
    ax.axhline(0, color="k", ls=":", lw=0.8, label="zero (contact)")
    _shade(ax, result.windows, "red", "cannot be followed")
    _shade(ax, result.balance_windows, "orange", "balance out of reach")
    ax.set(xlabel="t [s]", ylabel="margin [mm]", title="Collision margins")
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.14))   # below, off the data
    figs["margins.png"] = fig

    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for i, u in enumerate(UNITS):
        axes[0].plot(*envelope(t, 1e3 * result.schedule.xb[:, i]), lw=0.9, label=f"xb{u}")
        axes[1].plot(*envelope(t, 1e3 * result.schedule.xa[:, i]), lw=0.9, label=f"xa{u}")
    travel = 1e3 * result.limits["xb1"].travel_max_m
    for y, label in ((travel, "+travel"), (-travel, "−travel")):
        axes[0].axhline(y, color="r", lw=0.6, ls="--", label=label)
    axes[0].set(ylabel="winch offset [mm]", title="Offset plan")
    axes[1].set(xlabel="t [s]", ylabel="beam x [mm]")
    for ax in axes:
        ax.legend(fontsize=8)
    figs["schedule.png"] = fig
    for fig in figs.values():
        fig.tight_layout()
    return figs


def _reference_figures(t_s: np.ndarray, xc: np.ndarray, zc: np.ndarray, bounds: Boundaries) -> dict[str, Figure]:
    """``topview.png`` and ``boundaries.png``: the interface paths (x, z (K, 3) [m] in frame A) and
    the collision boundaries over ``t_s`` (K,) [s], which do not depend on the plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, Figure] = {}
    fig, ax = plt.subplots(figsize=(7, 7))
    for i, u in enumerate(UNITS):
        ax.plot(*path_envelope(1e3 * xc[:, i], 1e3 * zc[:, i]), lw=0.9, label=f"sp{u}")
    for name, (i, j) in (("31", (0, 1)), ("53", (1, 2))):
        crossed = xc[:, i] > xc[:, j]
        k = np.flatnonzero(np.diff(crossed.astype(np.int8))) + 1
        if k.size:
            ax.plot(1e3 * xc[k, i], 1e3 * zc[k, i], "x", ms=7, label=f"x crossing {name}")
    ax.set(xlabel="x [mm]", ylabel="z [mm]", title="Interface paths, top view (frame A)", aspect="equal")
    ax.legend(fontsize=8)
    figs["topview.png"] = fig

    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    axes[0].plot(*envelope(t_s, 1e3 * bounds.f31), lw=0.8, label="f31")
    axes[0].plot(*envelope(t_s, 1e3 * bounds.f53), lw=0.8, label="f53")
    axes[0].set(ylabel="f [mm]", title="Collision boundaries f: the least x distance neighbouring beams must keep")
    axes[0].legend(fontsize=8)
    axes[1].plot(*envelope(t_s, 1e3 * bounds.z31), lw=0.8, label="z31 = za3 − za1")
    axes[1].plot(*envelope(t_s, 1e3 * bounds.z53), lw=0.8, label="z53 = za5 − za3")
    axes[1].set(xlabel="t [s]", ylabel="z distance [mm]")
    axes[1].legend(fontsize=8)
    figs["boundaries.png"] = fig

    for fig in figs.values():
        fig.tight_layout()
    return figs


def early_pngs(reference: Reference, campaign: Campaign, gravity: TensionPlan | None) -> dict[str, bytes]:
    """The report's PNGs that do not depend on the plan, drawn from the reference and its tension
    plan ``gravity``: ``topview.png``, ``boundaries.png`` and the gravity section's. ``gravcomp
    check`` draws them beside the plan's QP (:func:`~gravcomp.pipeline.feasibility.check_campaign`'s
    ``beside``) and hands them to :func:`write_report`: the same bytes as it draws from the check's
    result (tested), since the check's paths and boundaries are the reference's."""
    position = reference.position
    bounds = boundaries(position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    return pngs({**_reference_figures(reference.t_s, position[:, :, 0], position[:, :, 2], bounds),
                 **gravity_report.gravity_figures(gravity)}, REPORT_DPI)


def write_report(result: Feasibility, campaign: Campaign, out_dir: Path, reference_path: Path | None = None,
                 images: Mapping[str, bytes] | None = None) -> dict:
    """Write ``report.md``, ``report.json`` and the figures into ``out_dir``, all or nothing;
    ``images``: figures already drawn (:func:`early_pngs`), by name, written as they are."""
    data = report_dict(result, campaign, reference_path)
    texts = {"report.json": json_text(data, out_dir / "report.json"), "report.md": report_markdown(data)}
    drawn = given_images(images, (REFERENCE_FIGURES, GRAVITY_FIGURES))
    figures = _plan_figures(result)
    if not drawn.keys() & set(REFERENCE_FIGURES):
        figures.update(_reference_figures(result.t_s, result.xc, result.zc, result.bounds))
    if not drawn.keys() & set(GRAVITY_FIGURES):
        figures.update(gravity_report.gravity_figures(result.gravity))
    write_outputs(out_dir, texts, figures, dpi=REPORT_DPI, images=drawn)
    return data
