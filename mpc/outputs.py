"""Rehearsal outputs, written atomically into ``DIR/<controller>/``.

``metrics.json`` schema (lengths in mm where the key says so):

- ``steps`` (under the controller), ``braking_steps`` (after a protective stop, to rest),
  ``wall_time_s`` (closed loop), ``preset``, ``qp_solver``;
- ``tracking_error_mm`` → ``xc1, xc3, xc5, zc1, zc3, zc5`` → ``{max, std}``: the units' true global
  x and z minus the reference (the paper's Table 4 layout; max of |error|, std of the error);
- ``states_mm`` → ``s7 … s11`` → ``{max, std}``: winch offsets and the balance states
  ``s10 = a1 − a2``, ``s11 = b1 − b2``;
- ``balance_mm`` → ``s10, s11`` → ``{max, std}`` (the same as in ``states_mm``), and
  ``balance_bound_mm``: the least max(|s10|, |s11|) any schedule within the winch limits can hold
  (:func:`gravcomp.pipeline.plan.balance_bound`; null without a plan);
- ``min_margin_mm`` → ``{a1, a2, b1, b2}`` along the true positions (f of the reference), braking
  included;
- ``margin_efficiency`` → ``{min, p5, median, share_95, excluded_samples}``: per sample, the worst
  margin over ``min(m*, plan.margin_target_m)``, m* the best achievable (:mod:`gravcomp.pipeline.plan`);
- ``negative_margin_samples``;
- ``solver`` → ``{fast_path_share, qp_solves, failures, fallbacks, safety_corrections,
  unsafe_commands, relaxed_margin_steps, margins_dropped_steps, correction_yielded_steps, guard_braked_steps}``;
- ``step_time_ms`` → ``{p50, p99, max}`` of the controller step;
- ``feasibility`` → ``{feasible, min_margin_m}`` of the pre-campaign check;
- ``faults``: per injected fault ``{name, start_s, end_s, axis, what_happened, worst_margin_mm,
  negative_margin, negative_margin_samples`` (both over the whole run) ``, worst_margin_during_mm,
  tracking_error_during_mm, tracking_error_after_mm, recovery_time_s, fallbacks, estimated,
  safety_corrections, unsafe, disturbance_torque_during_Nm}`` (the last: the largest joint torque
  of the tilted cables in the window, null without tensions);
- ``supervisor`` → ``{floor_mm, delay_max_s, lag_learnt_s, lag_used_max_s}`` (:mod:`gravcomp.mpc.supervisor`);
- ``protective_stop``: null, or, when the supervisor stopped the rig, ``{t_s, reason, margin,
  predicted_margin_mm, lag_s, min_margin_through_braking_mm, at_rest_t_s, rest_state_m,
  last_safe_t_s, last_safe_margins_mm, last_safe_state_m}`` (the last state whose true margins
  were all ≥ the floor);
- ``disturbance_torque_Nm`` → URDF joint name → ``{max, rms}``: the torque about its axis the
  tilted cables of the tracking error put on each joint, and ``tilt_force_N`` → ``sp{u}`` →
  ``{max, rms}``: the horizontal force at each interface (:mod:`gravcomp.mpc.disturbance`; both
  null when the reference has no tensions);
- ``tracking_traded``: true when some unit's max tracking error exceeds
  :data:`TRACKING_TRADE_MM` (the preset gave up tracking for balance).

``log.csv``, one row per step: ``t_s; ref_x{1,3,5}_m, ref_z{1,3,5}_m; cmd_{xa,xb,za}{1,3,5}_m;
pos_{xa,xb,za}{1,3,5}_m; s7_m … s11_m; a1_m, a2_m, b1_m, b2_m; path, status, step_ms``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.mpc.metrics import TRACKING_TRADE_MM, CheckSummary, Metrics
from gravcomp.mpc.rehearsal import ControllerRun
from gravcomp.pipeline.axes import AXIS_KINDS, THREE_UNITS, UnitLayout
from gravcomp.pipeline.campaign import PRESETS
from gravcomp.pipeline.envelope import envelope, path_envelope, plot_series
from gravcomp.pipeline.files import csv_lines, finite_or_raise, json_text, write_outputs

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from gravcomp.pipeline.feasibility import Check

LOG_FORMAT = "%.10g"
"""Number format of ``log.csv`` (10 significant digits: 0.1 µm on 1 km)."""

FIGURES = ("fig10_x.png", "fig11_z.png", "fig12_xz.png", "fig13_error_x.png", "fig14_error_z.png",
           "fig17_states_7_9.png", "fig18_states_10_11.png", "fig21_inputs_xa.png", "fig22_inputs_xb.png",
           "fig23_inputs_za.png")
DISTURBANCE_FIGURE = "disturbance.png"
"""The tilted cables' forces and the joints' torques over time (when the reference has tensions)."""

CAPTIONS = {
    "fig10_x.png": "Each unit's global x: the reference solid, the rig dashed in the same colour (they overlap at "
                   "this scale); the error, on the right axis in mm, is what to look at.",
    "fig11_z.png": "Each slider's z: the reference solid, the rig dashed; the error on the right axis in mm.",
    "fig12_xz.png": "The x–z paths of the interfaces (solid) and of the units (dashed), seen from the side.",
    "fig13_error_x.png": "The units' x tracking error against the true arm [mm]: its peaks come where the arm "
                         "accelerates; compare the scale with the other controllers'.",
    "fig14_error_z.png": "The sliders' z tracking error against the true arm [mm].",
    "fig17_states_7_9.png": "The winch offsets: how far each unit sits off its beam so the beams keep apart; with a "
                            "plan they follow it.",
    "fig18_states_10_11.png": "The balance states, the differences of the margins of the two sides (a1 − a2, "
                              "b1 − b2): zero means both pairs have the same room.",
    "fig21_inputs_xa.png": "The beams' commands [mm]: look for flat tops (travel) and kinks (speed limits).",
    "fig22_inputs_xb.png": "The winches' commands [mm]: the offsets the controller asks for; look for one held at "
                           "its travel.",
    "fig23_inputs_za.png": "The sliders' commands [mm]: each follows its interface's height; look for jumps.",
    DISTURBANCE_FIGURE: "What the tracking error costs the arm: the joint torques and the cables' horizontal forces "
                        "that a weightless arm would not feel.",
}
"""What to look at in each figure (report.html shows them as captions)."""


def log_columns(layout: UnitLayout = THREE_UNITS) -> list[str]:
    """The columns of ``log.csv`` for the layout's units: the reference, commands and positions by
    kind then unit (``cmd_xa1_m, cmd_xa3_m, …``), the offset and balance states
    (:attr:`~gravcomp.pipeline.axes.UnitLayout.offset_state_names`), the margins
    (:attr:`~gravcomp.pipeline.axes.UnitLayout.margin_names`), then the step's path, status, time."""
    units = layout.units
    cols = ["t_s", *[f"ref_x{u}_m" for u in units], *[f"ref_z{u}_m" for u in units]]
    cols += [f"cmd_{a}{u}_m" for a in AXIS_KINDS for u in units]
    cols += [f"pos_{a}{u}_m" for a in AXIS_KINDS for u in units]
    cols += [f"{s}_m" for s in layout.offset_state_names] + [f"{m}_m" for m in layout.margin_names]
    return [*cols, "path", "status", "step_ms"]


def _by_axis(values: np.ndarray, layout: UnitLayout) -> np.ndarray:
    """(K, 3n) in input order → (K, 3n) by kind then unit (``xa1, xa3, xa5, xb1, …, za5``)."""
    return values[:, np.concatenate([layout.xa, layout.xb, layout.za])]


def log_csv(result: ControllerRun) -> str:
    log = result.log
    lay = log.layout
    numeric = np.column_stack([log.t_s, log.ref_x, log.ref_z, _by_axis(log.command, lay),
                               _by_axis(log.position, lay), log.states, log.margins])
    finite_or_raise(numeric, log_columns(lay), "log.csv")
    lines = csv_lines(numeric, LOG_FORMAT)
    rows = [f"{line},{p},{s},{ms:.4f}" for line, p, s, ms in zip(lines, log.path, log.status, log.step_ms,
                                                                   strict=True)]
    return ",".join(log_columns(lay)) + "\n" + "\n".join(rows) + "\n"


def report_markdown(result: ControllerRun, feasibility_line: str) -> str:
    """``report.md`` of one controller's run; ``feasibility_line``: the check's verdict."""
    m = result.metrics
    lines = [f"# Rehearsal: {result.name} (preset {m.preset})", "", f"Feasibility check: {feasibility_line}", ""]
    trade = m.traded
    if trade:
        worst = max(trade, key=lambda k: m.tracking_error_mm[k].max)
        why = ("This preset gives up tracking for balance where the balanced state needs it; gravity "
               "compensation needs tracking." if m.preset in PRESETS else
               "This controller tracks each axis on its own; where its winches move out of the way, the "
               "beams must mirror them and reach their limits.")
        lines += [f"**Tracking was traded:** the max error exceeds {TRACKING_TRADE_MM} mm on {', '.join(trade)} "
                  f"(worst {worst}: {m.tracking_error_mm[worst].max:.1f} mm). {why}", ""]
    t = m.step_time_ms
    lines += [f"{m.steps} steps in {m.wall_time_s:.1f} s; controller step p50 {t.p50:.3f} ms, "
              f"p99 {t.p99:.3f} ms, max {t.max:.3f} ms.", "",
              "## Tracking error (paper Table 4 layout)", "", "| trajectory | max [mm] | std [mm] |", "|---|---|---|"]
    for k, v in m.tracking_error_mm.items():
        lines.append(f"| {k} | {v.max:.4f} | {v.std:.4f} |")
    states = result.log.layout.offset_state_names
    lines += ["", f"## States {states[0][1:]}–{states[-1][1:]}", "", "| state | max [mm] | std [mm] |", "|---|---|---|"]
    for k, v in m.states_mm.items():
        lines.append(f"| {k} | {v.max:.2f} | {v.std:.2f} |")
    lines += ["", "## Safety", "", "| margin | min [mm] |", "|---|---|"]
    for k, mm in m.min_margin_mm.items():
        lines.append(f"| {k} | {mm:.2f} |")
    s = m.solver
    lines += ["", f"Samples with a negative margin: {m.negative_margin_samples}.",
              f"Steps: fast path {100 * s.fast_path_share:.1f} %, QP ({m.qp_solver}) {s.qp_solves}, "
              f"solver failures {s.failures}, fallbacks {s.fallbacks}, safety-layer corrections "
              f"{s.safety_corrections} (of which still unsafe {s.unsafe_commands}), steps with the margin "
              f"target lowered because the reference allows less {s.relaxed_margin_steps}.", ""]
    if m.disturbance_torque_Nm is not None and m.tilt_force_N is not None:
        lines += ["## What the tracking error costs the arm", "",
                  "The tilted cables push the interfaces sideways (F e / L) and the joints feel it about their "
                  "axes (Jᵀ f), as an arm in orbit would not.", "",
                  "| | max | rms |", "|---|---|---|"]
        lines += [f"| {k} torque | {v.max:.4f} N·m | {v.rms:.4f} N·m |" for k, v in m.disturbance_torque_Nm.items()]
        lines += [f"| {k} force | {v.max:.4f} N | {v.rms:.4f} N |" for k, v in m.tilt_force_N.items()]
        lines.append("")
    figures = FIGURES + ((DISTURBANCE_FIGURE,) if result.disturbance is not None else ())
    lines.append("Figures: " + ", ".join(f"`{f}`" for f in figures) + ".")
    stop = m.protective_stop
    if stop:
        safe = ("no earlier state kept every margin above the floor" if stop.last_safe_t_s is None else
                f"the last state with every margin ≥ the floor was at {stop.last_safe_t_s:.2f} s")
        lines += ["", f"**Protective stop at {stop.t_s:.2f} s:** {stop.reason}. The arm was halted and every "
                  f"axis braked at its limit; at rest at {stop.at_rest_t_s:.2f} s, the least margin through the "
                  f"braking was {stop.min_margin_through_braking_mm:.1f} mm (true positions); {safe} "
                  "(`metrics.json` has both states)."]
    if m.faults:
        lines += ["", "## Faults", "", "Worst margin and negative samples over the whole run.", "",
                  "| fault | window [s] | what happened | worst margin [mm] | negative samples | "
                  "error during [mm] | error after [mm] | recovery [s] | joint torque during [N·m] |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for f in m.faults:
            rec = "—" if f.recovery_time_s is None else f"{f.recovery_time_s:.2f}"
            torque = "—" if f.disturbance_torque_during_Nm is None else f"{f.disturbance_torque_during_Nm:.3f}"
            lines.append(f"| {f.name} | {f.start_s:g}–{f.end_s:g} | {f.what_happened} | "
                         f"{f.worst_margin_mm:.1f} | {f.negative_margin_samples} | "
                         f"{f.tracking_error_during_mm:.3f} | {f.tracking_error_after_mm:.3f} | {rec} | {torque} |")
    return "\n".join(lines) + "\n"


def mark_events(ax, metrics: Metrics, color: str = "red", label: str = "") -> None:
    """Shade each fault window of ``metrics`` and draw its protective stop on a time axis."""
    for f in metrics.faults:
        ax.axvspan(f.start_s, f.end_s, color="orange", alpha=0.15, lw=0)
    stop = metrics.protective_stop
    if stop is not None:
        ax.axvline(stop.t_s, color=color, lw=1.0, ls="-.", label=f"{label} protective stop".strip())


def _figures(result: ControllerRun) -> dict[str, Figure]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = result.log
    lay = log.layout
    UNITS = lay.units
    t = log.t_s
    X = log.position[:, lay.xa] + log.position[:, lay.xb]
    Z = log.position[:, lay.za]
    names = lay.offset_state_names
    n = lay.n_units
    figs: dict[str, Figure] = {}

    def series(name: str, title: str, ylabel: str, curves: list[tuple[np.ndarray, str, dict]]) -> None:
        fig, ax = plt.subplots(figsize=(11, 4))
        for y, label, style in curves:
            plot_series(ax, t, y, label=label, **style)
        mark_events(ax, result.metrics)
        ax.set(xlabel="t [s]", ylabel=ylabel, title=title)
        if curves:
            ax.legend(fontsize=8, ncol=3)
        fig.tight_layout()
        figs[name] = fig

    def followed(name: str, title: str, label: str, ref: np.ndarray, actual: np.ndarray) -> None:
        """Reference solid, the rig dashed (same colour), the error on a second axis."""
        fig, ax = plt.subplots(figsize=(11, 4.5))
        err_ax = ax.twinx()
        for i, u in enumerate(UNITS):
            ax.plot(*envelope(t, 1e3 * ref[:, i]), color=f"C{i}", lw=1.2, label=f"{label}{u} reference")
            ax.plot(*envelope(t, 1e3 * actual[:, i]), color=f"C{i}", lw=1.0, ls="--", label=f"{label}{u} rig")
            plot_series(err_ax, t, 1e3 * (actual[:, i] - ref[:, i]), color=f"C{i}", lw=0.5, ls=":",
                        label=f"{label}{u} error")
        mark_events(ax, result.metrics)
        ax.set(xlabel="t [s]", ylabel=f"{label} [mm]", title=title)
        err_ax.set(ylabel="error, rig − reference [mm] (dotted)")
        lines, labels = ax.get_legend_handles_labels()
        more, more_labels = err_ax.get_legend_handles_labels()
        ax.legend(lines + more, labels + more_labels, fontsize=7, ncol=3, loc="upper center",
                  bbox_to_anchor=(0.5, -0.14))
        fig.tight_layout()
        figs[name] = fig

    followed("fig10_x.png", "Reference and actual x of the units (Fig. 10)", "x", log.ref_x, X)
    followed("fig11_z.png", "Reference and actual z of the units (Fig. 11)", "z", log.ref_z, Z)
    fig, ax = plt.subplots(figsize=(7, 7))
    for i, u in enumerate(UNITS):
        ax.plot(*path_envelope(1e3 * log.ref_x[:, i], 1e3 * log.ref_z[:, i]), color=f"C{i}", lw=1.2,
                label=f"sp{u} reference")
        ax.plot(*path_envelope(1e3 * X[:, i], 1e3 * Z[:, i]), color=f"C{i}", lw=1.0, ls="--", label=f"unit {u}")
    ax.set(xlabel="x [mm]", ylabel="z [mm]", title="x–z paths (Fig. 12)", aspect="equal")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figs["fig12_xz.png"] = fig
    series("fig13_error_x.png", "Tracking error in x (Fig. 13)", "error [mm]",
           [(1e3 * log.error_x[:, i], f"xc{u}", {"lw": 0.7}) for i, u in enumerate(UNITS)])
    series("fig14_error_z.png", "Tracking error in z (Fig. 14)", "error [mm]",
           [(1e3 * log.error_z[:, i], f"zc{u}", {"lw": 0.7}) for i, u in enumerate(UNITS)])
    series("fig17_states_7_9.png", f"Winch offsets, states {names[0][1:]}–{names[n - 1][1:]} (Fig. 17)",
           "offset [mm]", [(1e3 * log.states[:, j], f"{names[j]} (xb{u})", {"lw": 0.8}) for j, u in enumerate(UNITS)])
    margin_names = lay.margin_names
    balance = f"Balance states {names[n][1:]}–{names[-1][1:]}" if len(names) > n else "No balance states (two units)"
    series("fig18_states_10_11.png", f"{balance} (Fig. 18)", "margin difference [mm]",
           [(1e3 * log.states[:, n + b], f"{names[n + b]} = {margin_names[i]} − {margin_names[j]}", {"lw": 0.8})
            for b, (i, j) in enumerate(lay.balance_pairs())])
    inputs = (("fig21_inputs_xa.png", lay.xa, "xa", 21), ("fig22_inputs_xb.png", lay.xb, "xb", 22),
              ("fig23_inputs_za.png", lay.za, "za", 23))
    for name, axes, label, number in inputs:
        series(name, f"Inputs {label} (Fig. {number})", f"{label} command [mm]",
               [(1e3 * log.command[:, a], f"{label}{u}", {"lw": 0.8}) for a, u in zip(axes, UNITS, strict=True)])
    dist = result.disturbance
    if dist is not None:
        fig, axes2 = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
        for j, joint in enumerate(dist.joint_names):
            plot_series(axes2[0], dist.t_s, dist.torque_Nm[:, j], lw=0.8, label=joint)
        for i, u in enumerate(dist.units):
            plot_series(axes2[1], dist.t_s, np.linalg.norm(dist.force_N[:, i], axis=1), lw=0.8, label=f"sp{u}")
        axes2[0].set(ylabel="torque [N·m]", title="What the tracking error costs the arm: joint torques (Jᵀ f)")
        axes2[1].set(xlabel="t [s]", ylabel="|force| [N]", title="Horizontal force of each tilted cable (F e / L)")
        for ax in axes2:
            ax.legend(fontsize=8, ncol=4)
        fig.tight_layout()
        figs[DISTURBANCE_FIGURE] = fig
    return figs


def completed_metrics(metrics: Metrics, feasibility: Check) -> Metrics:
    """A run's metrics with the check's verdict on the campaign: the ``metrics.json`` content."""
    return dataclasses.replace(metrics, feasibility=CheckSummary(feasible=feasibility.feasible,
                                                                 min_margin_m=feasibility.min_margin_m))


def write_rehearsal(result: ControllerRun, out_dir: Path, verdict: str, texts: bool = True,
                    figures: bool = True) -> None:
    """Write ``metrics.json``, ``log.csv``, ``report.md`` (``texts``) and the figures (``figures``)
    into ``out_dir``, all or none; ``verdict``: the check's first line. The two halves apart are
    what :meth:`gravcomp.mpc.workflow.Rehearsal.write_staged` runs side by side."""
    written = {"metrics.json": json_text(result.metrics.to_dict(), out_dir / "metrics.json"),
               "log.csv": log_csv(result), "report.md": report_markdown(result, verdict)} if texts else {}
    write_outputs(out_dir, written, _figures(result) if figures else {}, dpi=100)
