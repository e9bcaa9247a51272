"""The check's report for any number of units: ``report.md``, ``report.json`` and one figure,
from a :class:`gravcomp.pipeline.feasibility.UnitsCheck` (the three-unit report, with its elastic
schedule, balance bound and crossings, is :mod:`gravcomp.pipeline.feasibility_report`).

``report.json``: ``units``, ``feasible``, ``clearance_m``; ``min_margin_m`` and ``min_margin_t_s``
(the least best worst margin per sample, the bound every schedule is measured against);
``needs_avoidance`` and ``zero_offset_min_margin_m``; ``margins`` (the margin names, by the
documented scheme of :class:`gravcomp.pipeline.axes.UnitLayout`); ``windows`` (``start_s, end_s,
constraint, shortfall_m, excess, excess_unit``); ``followed`` (``coordinate, start_s, end_s, max_m,
rejoined``: where the rig follows a unit at its limits, :mod:`gravcomp.pipeline.followable`);
``zero_offset_windows``; ``plan`` (null, or
``min_margin_m``, ``bound_gap_m`` = the least best margin less the plan's worst, ``balance_max_m``,
``travel_used_m`` by unit, ``shortfall_windows``, ``variables``, ``rows``, ``solve_time_s``) and
``plan_status``; ``campaign`` (path, SHA-256); ``gravity`` and ``gravity_unavailable`` as in the
three-unit report (:mod:`gravcomp.pipeline.gravity_report`), ``feasible`` false too where a tension
leaves its limits and ``collision_feasible`` the collision check's alone. All lengths in metres,
times in seconds.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from gravcomp.pipeline import gravity_report
from gravcomp.pipeline.axes import UnitLayout
from gravcomp.pipeline.envelope import envelope
from gravcomp.pipeline.feasibility_report import REPORT_DPI
from gravcomp.pipeline.files import given_images, json_text, write_outputs
from gravcomp.pipeline.followable import departures_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from gravcomp.pipeline.campaign import Campaign
    from gravcomp.pipeline.feasibility import UnitsCheck

FIGURES: tuple[str, ...] = ("margins.png",)

CAPTIONS = {"margins.png": "The worst margin per sample: the best any offsets allow, the plan's (dashed) and with "
                           "every offset at zero (grey), against the clearance (red). Where the plan's curve meets "
                           "the best one, the plan holds all the rig allows."}
"""What to look at in the figure (the rehearsal's report.html shows it as its caption)."""


def units_report_dict(result: UnitsCheck, campaign: Campaign) -> dict:
    """The ``report.json`` content (module docstring)."""
    plan = result.plan
    return {
        "units": list(result.units),
        "feasible": result.feasible and result.gravity_feasible,
        "collision_feasible": result.feasible,
        "clearance_m": result.clearance_m,
        "min_margin_m": result.min_margin_m,
        "min_margin_t_s": result.min_margin_t_s,
        "needs_avoidance": result.needs_avoidance,
        "zero_offset_min_margin_m": float(result.zero_offset_margins_m.min()),
        "margins": list(UnitLayout(result.units).margin_names),
        "windows": [w.as_dict() for w in result.windows],
        "followed": departures_of(result.followed),
        "zero_offset_windows": [w.as_dict() for w in result.zero_offset_windows],
        "plan": None if plan is None else {
            "min_margin_m": plan.min_margin_m, "bound_gap_m": result.min_margin_m - plan.min_margin_m,
            "balance_max_m": plan.balance_max_m, "travel_used_m": plan.travel_used_m,
            "shortfall_windows": [{"start_s": w.start_s, "end_s": w.end_s, "shortfall_m": w.shortfall_m}
                                  for w in plan.shortfall_windows],
            "variables": plan.variables, "rows": plan.rows, "solve_time_s": plan.solve_time_s},
        "plan_status": result.plan_status,
        "campaign": {"path": str(campaign.path), "sha256": campaign.sha256},
        "gravity": gravity_report.gravity_dict(result.gravity),
        "gravity_unavailable": None if result.gravity is not None else gravity_report.UNAVAILABLE,
    }


def units_verdict(result: UnitsCheck) -> str:
    """The report's first line."""
    units = ", ".join(map(str, result.units))
    best = f"worst achievable margin {1e3 * result.min_margin_m:.1f} mm at {result.min_margin_t_s:.2f} s"
    if result.feasible and result.plan is not None:
        return (f"FEASIBLE ({len(result.units)} units: {units}): {best}; the plan keeps every margin ≥ "
                f"{1e3 * result.plan.min_margin_m:.1f} mm (clearance {1e3 * result.clearance_m:.1f} mm)")
    worst = max(result.windows, key=lambda w: w.shortfall_m) if result.windows else None
    where = "" if worst is None else (f"; worst {worst.constraint} {worst.start_s:.2f}–{worst.end_s:.2f} s, short by "
                                      f"{1e3 * worst.shortfall_m:.1f} mm")
    if result.feasible and not result.gravity_feasible and result.gravity is not None:
        return (f"NOT FEASIBLE ({len(result.units)} units: {units}): {len(result.gravity.windows())} window(s) where a "
                f"cable's tension leaves its limits; collisions: {best}, the plan keeps the clearance")
    return (f"NOT FEASIBLE ({len(result.units)} units: {units}): {best} against the clearance "
            f"{1e3 * result.clearance_m:.1f} mm; {len(result.windows)} window(s){where}")


def units_report_markdown(data: dict, verdict: str) -> str:
    lines = [f"# Feasibility check ({len(data['units'])} units)", "", verdict, "",
             f"Margins checked: {', '.join(data['margins'])} (beam against beam; each inner unit against its "
             "neighbours' beams).", ""]
    plan = data["plan"]
    if plan is None:
        lines += [f"No offset plan: {data['plan_status']}.", ""]
    else:
        used = ", ".join(f"{k} {1e3 * v:.1f} mm" for k, v in plan["travel_used_m"].items())
        lines += [f"Plan: worst margin {1e3 * plan['min_margin_m']:.1f} mm, {1e3 * plan['bound_gap_m']:.1f} mm below "
                  f"the best achievable per sample; balance max {1e3 * plan['balance_max_m']:.1f} mm; travel used "
                  f"{used}; {plan['variables']} variables, {plan['rows']} rows, {plan['solve_time_s']:.2f} s.", ""]
    lines += [f"Zero offsets: least margin {1e3 * data['zero_offset_min_margin_m']:.1f} mm"
              + (" (avoidance needed)." if data["needs_avoidance"] else "."), ""]
    if data["windows"]:
        lines += ["| window [s] | constraint | short by [mm] |", "|---|---|---|"]
        lines += [f"| {w['start_s']:.2f}–{w['end_s']:.2f} | {w['constraint']} | {1e3 * w['shortfall_m']:.1f} |"
                  for w in data["windows"]]
        lines.append("")
    lines += gravity_report.gravity_markdown(data["gravity"])
    gravity = ", `tensions.png`, `joint_moments.png` (the gravity compensation)" if data["gravity"] else ""
    lines.append(f"Figures: `margins.png` (the best margin per sample, the plan's worst, the clearance){gravity}.")
    return "\n".join(lines) + "\n"


def _figures(result: UnitsCheck) -> dict[str, Figure]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(*envelope(result.t_s, 1e3 * result.best_margin_m), lw=0.8, label="best achievable (per sample)")
    if result.plan is not None:
        ax.plot(*envelope(result.t_s, 1e3 * result.plan.margins.min(axis=1)), lw=0.8, ls="--",
                label="plan's worst margin")
    ax.plot(*envelope(result.t_s, 1e3 * result.zero_offset_margins_m.min(axis=1)), lw=0.6, color="0.6",
            label="zero offsets")
    ax.axhline(1e3 * result.clearance_m, color="red", lw=0.8, label="clearance")
    ax.set(xlabel="t [s]", ylabel="worst margin [mm]", title=f"Margins, units {', '.join(map(str, result.units))}")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return {"margins.png": fig}


def write_units_report(result: UnitsCheck, campaign: Campaign, out_dir: Path,
                       images: Mapping[str, bytes] | None = None) -> dict:
    """Write ``report.md``, ``report.json`` and the figures into ``out_dir``, all or nothing;
    ``images``: the gravity section's figures already drawn (``pngs(gravity_figures(…))``, beside
    the plan's QP), by name, written as they are."""
    data = units_report_dict(result, campaign)
    verdict = units_verdict(result)
    drawn = given_images(images, (gravity_report.FIGURES,))
    figures = _figures(result)
    if not drawn:
        figures.update(gravity_report.gravity_figures(result.gravity))
    write_outputs(out_dir, {"report.json": json_text(data, out_dir / "report.json"),
                            "report.md": units_report_markdown(data, verdict)}, figures, dpi=REPORT_DPI, images=drawn)
    return data
