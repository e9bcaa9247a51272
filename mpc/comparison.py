"""Side by side: the MPC and the paper's baselines on the same reference and plant (§4.3).

Writes into the rehearsal's directory, next to each controller's own folder:

- ``comparison.json``: each controller's name → the same keys as its ``metrics.json``;
- ``comparison.md``: the paper's Table 4 layout (max and std of the tracking error per trajectory
  [mm], one column per controller), the same for states 7–11, the minimum margins, and where the
  MPC does not win;
- ``fig15_error_x_compared.png``, ``fig16_error_z_compared.png``, ``fig19_states_7_9_compared.png``,
  ``fig20_states_10_11_compared.png``, ``inputs_compared.png``;
- ``report.html`` is written beside them by :mod:`gravcomp.mpc.report` (every figure embedded);
- with ``animate``: ``<controller>/topview.gif`` for each controller animated, the rig seen from
  above over the campaign.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.mpc.metrics import Metrics, Spread
from gravcomp.mpc.outputs import mark_events
from gravcomp.mpc.rehearsal import ControllerRun
from gravcomp.pipeline.envelope import envelope
from gravcomp.pipeline.files import AtomicBatch, json_text, write_outputs

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURES = ("fig15_error_x_compared.png", "fig16_error_z_compared.png", "fig19_states_7_9_compared.png",
           "fig20_states_10_11_compared.png", "inputs_compared.png")

CAPTIONS = {
    "fig15_error_x_compared.png": "The units' x tracking error, one panel per unit, one colour and line style per "
                                  "controller (the largest drawn first, under the others).",
    "fig16_error_z_compared.png": "The sliders' z tracking error, as Fig. 15.",
    "fig19_states_7_9_compared.png": "The winch offsets of every controller: where they move apart, the "
                                     "controllers avoid the beams differently.",
    "fig20_states_10_11_compared.png": "The balance states of every controller: nearer zero means the room is "
                                       "shared more evenly between the pairs.",
    "inputs_compared.png": "The commands, one panel per kind of axis, one colour per controller, one line style "
                           "per unit.",
    "topview.gif": "The rig seen from above over the campaign, time-compressed, in mm: beams (grey), sliders with "
                   "their winch travel (orange), units (blue), interfaces (x) and the collision boundary ahead of "
                   "each beam (red): a unit should stay over its x, and no beam inside a red band.",
}
"""What to look at in each figure (report.html shows them as captions)."""

GIF_FRAMES = 200
"""Frames of the top-view animation over the whole campaign (time-compressed)."""

GIF_FPS = 20


def comparison_dict(metrics: dict[str, Metrics]) -> dict[str, dict]:
    """``comparison.json``: name → metrics (the same keys as each ``metrics.json``)."""
    return {name: m.to_dict() for name, m in metrics.items()}


@dataclass(frozen=True)
class Section:
    """One part of the comparison: a title and a table (a header and rows of cells), or
    statements; the markdown and the HTML are both rendered from these."""

    title: str
    header: tuple[str, ...] = ()
    rows: tuple[tuple[str, ...], ...] = ()
    statements: tuple[str, ...] = ()


def _max_std_rows(rows: list[str], names: list[str], cell: Callable[[str, str], Spread], digits: int,
                  ) -> tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]:
    header = ("", *(f"{n} max" for n in names), *(f"{n} std" for n in names))
    body = tuple((r, *(f"{cell(n, r).max:.{digits}f}" for n in names), *(f"{cell(n, r).std:.{digits}f}" for n in names))
                 for r in rows)
    return header, body


def _versus(mine: float, theirs: float, noise: float, higher_is_better: bool) -> str:
    """``win``, ``loss`` or ``tie`` (the difference within ``noise``)."""
    gain = (mine - theirs) if higher_is_better else (theirs - mine)
    return "tie" if abs(gain) <= noise else ("win" if gain > 0 else "loss")


def verdicts(metrics: dict[str, Metrics], noise_mm: float = 0.0) -> list[str]:
    """Plain statements: every protective stop, then where the MPC (when it ran) wins and where
    it does not. A difference of at most ``noise_mm`` [mm] (the plant's noise,
    :func:`gravcomp.mpc.report.noise_floor_mm`) is neither a win nor a loss: it is said to be
    within the noise."""
    lines = [f"PROTECTIVE STOP: {n} stopped at {m.protective_stop.t_s:.2f} s ({m.protective_stop.reason}); "
             f"a run cut short is a failed run and is not ranked." for n, m in metrics.items() if m.protective_stop]
    if "mpc" not in metrics or metrics["mpc"].protective_stop:
        return lines
    mpc = metrics["mpc"]
    within = f"within the plant's noise ({noise_mm:.4f} mm)"
    for other in (n for n in metrics if n != "mpc" and not metrics[n].protective_stop):
        m = metrics[other]
        outcome: dict[str, list[str]] = {"win": [], "tie": [], "loss": []}
        outcome[_versus(mpc.worst_margin_mm, m.worst_margin_mm, noise_mm, True)].append("worst margin")
        share = mpc.margin_efficiency.share_95 >= m.margin_efficiency.share_95   # a share [-], not a length
        outcome["win" if share else "loss"].append("margin efficiency (share of samples ≥ 95 % of the best)")
        for st in mpc.balance_mm:
            for k in ("max", "std"):
                outcome[_versus(getattr(mpc.balance_mm[st], k), getattr(m.balance_mm[st], k), noise_mm, False)] \
                    .append(f"balance {st} {k}")
        lost = outcome["loss"]
        lines.append(f"The MPC does not beat {other} on: {', '.join(lost)}." if lost else
                     f"The MPC beats {other} on worst margin, margin efficiency and balance (max and std)"
                     + (f", except {', '.join(outcome['tie'])}, {within}." if outcome["tie"] else "."))
        if lost and outcome["tie"]:
            lines.append(f"The MPC and {other} are {within} on: {', '.join(outcome['tie'])}.")
        tracking = {t: _versus(v.max, m.tracking_error_mm[t].max, noise_mm, False)
                    for t, v in mpc.tracking_error_mm.items()}
        worse = [t for t, o in tracking.items() if o == "loss"]
        ties = [t for t, o in tracking.items() if o == "tie"]
        if worse:
            lines.append(f"The MPC does not beat {other} on max tracking error in {', '.join(worse)}.")
        elif ties:
            lines.append(f"The MPC beats {other} on max tracking error except in {', '.join(ties)}, {within}."
                         if len(ties) < len(tracking) else
                         f"The MPC and {other} track {within} of each other in every trajectory: no win.")
        else:
            lines.append(f"The MPC beats {other} on max tracking error in every trajectory.")
        if mpc.balance_mm:   # two units have no balance states
            s_mpc = max(v.std for v in mpc.balance_mm.values())
            s_oth = max(v.std for v in m.balance_mm.values())
            rel = "closer to" if s_mpc < s_oth else "not closer to"
            names = list(mpc.balance_mm)
            lines.append(f"States {names[0][1:]}–{names[-1][1:]} (balance): std up to {s_mpc:.1f} mm for the MPC "
                         f"against {s_oth:.1f} mm for {other} — the MPC keeps them {rel} zero.")
        if m.negative_margin_samples or mpc.negative_margin_samples:
            lines.append(f"Negative-margin samples: MPC {mpc.negative_margin_samples}, {other} "
                         f"{m.negative_margin_samples}.")
    return lines


INTRO = "Same reference, same plant, same initial state; the baselines keep the safety layer."


def comparison_sections(metrics: dict[str, Metrics], noise_mm: float = 0.0) -> list[Section]:
    """The comparison's tables and verdicts, controller by controller in the given order
    (``noise_mm``: :func:`verdicts`)."""
    names = list(metrics)
    first = next(iter(metrics.values()))
    header, rows = _max_std_rows(list(first.tracking_error_mm), names, lambda n, r: metrics[n].tracking_error_mm[r], 4)
    out = [Section("Tracking error [mm] (paper Table 4 layout)", header, rows)]
    states = list(first.states_mm)
    header, rows = _max_std_rows(states, names, lambda n, r: metrics[n].states_mm[r], 1)
    out.append(Section(f"States {states[0][1:]}–{states[-1][1:]} [mm]", header, rows))
    margins: list[tuple[str, ...]] = [(mg, *(f"{metrics[n].min_margin_mm[mg]:.1f}" for n in names))
                                      for mg in first.min_margin_mm]
    margins += [
        ("negative samples", *(str(metrics[n].negative_margin_samples) for n in names)),
        ("safety corrections", *(str(metrics[n].solver.safety_corrections) for n in names)),
        ("margin efficiency min", *(f"{metrics[n].margin_efficiency.min:.3f}" for n in names)),
        ("≥ 95 % of best [%]", *(f"{100 * metrics[n].margin_efficiency.share_95:.2f}" for n in names)),
        ("protective stop", *("none" if not (stop := metrics[n].protective_stop) else f"{stop.t_s:.2f} s"
                              for n in names)),
    ]
    if first.balance_bound_mm is not None:
        margins.append(("balance bound [mm]", f"{first.balance_bound_mm:.1f} (no schedule within the winch limits "
                        "holds max(|s10|, |s11|) lower)", *([""] * (len(names) - 1))))
    margins.append(("step p50 [ms]", *(f"{metrics[n].step_time_ms.p50:.3f}" for n in names)))
    out.append(Section("Minimum margins [mm]", ("", *names), tuple(margins)))
    torques = {n: t for n in names if (t := metrics[n].disturbance_torque_Nm) is not None}
    forces = {n: f for n in names if (f := metrics[n].tilt_force_N) is not None}
    if len(torques) == len(names) == len(forces):   # every run had the tensions
        cost: list[tuple[str, ...]] = [(f"{j} torque max [N·m]", *(f"{torques[n][j].max:.4f}" for n in names))
                                       for j in torques[names[0]]]
        cost += [(f"{u} force max [N]", *(f"{forces[n][u].max:.4f}" for n in names)) for u in forces[names[0]]]
        worst = {n: max(v.max for v in torques[n].values()) for n in names}
        ranked = sorted(names, key=lambda n: worst[n])
        out.append(Section("What the tracking error costs the arm", ("", *names), tuple(cost),
                           ("Ranked by the largest joint torque the tilted cables put on the arm (least first): "
                            + ", ".join(f"{n} {worst[n]:.4f} N·m" for n in ranked) + ".",)))
    out.append(Section("Verdict", statements=tuple(verdicts(metrics, noise_mm))))
    return out


ESCAPED_PIPE = "\\|"
"""A ``|`` inside a markdown table cell."""


def _md_row(cells: tuple[str, ...]) -> str:
    """A markdown table row; a ``|`` inside a cell is escaped."""
    return "|" + "|".join(f" {c.replace('|', ESCAPED_PIPE)} " if c else " " for c in cells) + "|"


def comparison_markdown(metrics: dict[str, Metrics], verdict: str, noise_mm: float = 0.0) -> str:
    """``comparison.md`` (``noise_mm``: :func:`verdicts`)."""
    lines = ["# Comparison of controllers", "", f"Feasibility check: {verdict}", "", INTRO, ""]
    for section in comparison_sections(metrics, noise_mm):
        lines += [f"## {section.title}", ""]
        if section.header:
            lines.append(_md_row(section.header))
            lines.append("|" + "---|" * len(section.header))
            lines += [_md_row(row) for row in section.rows]
        lines += [f"- {v}" for v in section.statements]
        lines.append("")
    return "\n".join(lines[:-1]) + "\n"


def _figures(results: dict[str, ControllerRun]) -> dict[str, Figure]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, Figure] = {}
    lay = next(iter(results.values())).log.layout
    units, n = lay.units, lay.n_units
    names = lay.offset_state_names

    styles = ("-", "--", ":", "-.")
    colour = {ctl: f"C{j}" for j, ctl in enumerate(results)}
    style = {ctl: styles[j % len(styles)] for j, ctl in enumerate(results)}

    def grid(name: str, title: str, ylabel: str, series) -> None:
        fig, axes = plt.subplots(n, 1, figsize=(11, 7 * max(1.0, n / 3)), sharex=True)
        for i, ax in enumerate(axes):
            # the largest first, so that the smaller ones are drawn over it and stay visible
            curves = sorted(((ctl, series(res, i)) for ctl, res in results.items()),
                            key=lambda c: -float(np.nanmax(np.abs(c[1]))) if len(c[1]) else 0.0)
            for ctl, y in curves:
                ax.plot(*envelope(results[ctl].log.t_s, y), lw=0.8, color=colour[ctl], ls=style[ctl], label=ctl)
            for ctl, res in results.items():
                mark_events(ax, res.metrics, colour[ctl], ctl)
            ax.set(ylabel=ylabel.format(u=units[i]))
            ax.legend(fontsize=7, loc="upper right")
        axes[0].set_title(title)
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        figs[name] = fig

    grid("fig15_error_x_compared.png", "Tracking error in x (Fig. 15)", "xc{u} error [mm]",
         lambda r, i: 1e3 * r.log.error_x[:, i])
    grid("fig16_error_z_compared.png", "Tracking error in z (Fig. 16)", "zc{u} error [mm]",
         lambda r, i: 1e3 * r.log.error_z[:, i])
    grid("fig19_states_7_9_compared.png", f"Winch offsets, states {names[0][1:]}–{names[n - 1][1:]} (Fig. 19)",
         "xb{u} [mm]", lambda r, i: 1e3 * r.log.states[:, i])
    pairs = lay.balance_pairs()
    fig, axes = plt.subplots(max(len(pairs), 1), 1, figsize=(11, 2.75 * max(len(pairs), 1)), sharex=True,
                             squeeze=False)
    for j, ax in enumerate(axes[: len(pairs), 0]):
        for ctl, res in results.items():
            ax.plot(*envelope(res.log.t_s, 1e3 * res.log.states[:, n + j]), lw=0.7, label=ctl)
        i, k = pairs[j]
        ax.set(ylabel=f"{names[n + j]} = {lay.margin_names[i]} − {lay.margin_names[k]} [mm]")
        ax.legend(fontsize=7, loc="upper right")
    axes = axes[:, 0]
    axes[0].set_title(f"Balance states {names[n][1:]}–{names[-1][1:]} (Fig. 20)" if pairs else
                      "No balance states (two units) (Fig. 20)")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    figs["fig20_states_10_11_compared.png"] = fig
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    unit_styles = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3)))
    for ax, axes_idx, label in zip(axes, (lay.xa, lay.xb, lay.za), ("xa", "xb", "za"), strict=True):
        for ctl, res in results.items():   # one colour per controller, one line style per unit
            for j, a in enumerate(axes_idx):
                ax.plot(*envelope(res.log.t_s, 1e3 * res.log.command[:, a]), lw=0.7, color=colour[ctl],
                        ls=unit_styles[j % len(unit_styles)], label=ctl if j == 0 else None)
            mark_events(ax, res.metrics, colour[ctl], ctl)
        for j, u in enumerate(units):   # the units' line styles, in black
            ax.plot([], [], color="k", lw=0.7, ls=unit_styles[j % len(unit_styles)], label=f"{label}{u}")
        ax.set(ylabel=f"{label} command [mm]")
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    axes[0].set_title("Inputs compared: one colour per controller, one line style per unit")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    figs["inputs_compared.png"] = fig
    return figs


def animate(result: ControllerRun, f: np.ndarray, out: Path, frames: int = GIF_FRAMES,
            travel_m: float | None = None) -> int:
    """A GIF of the rig seen from above (x–z, frame A, in mm) over the campaign, ``frames`` frames
    time-compressed: each beam (a grey line along z at its x), its slider (orange, ±``travel_m``
    [m] of winch travel about the beam; the largest offset of the run without it), its unit (blue
    dot, numbered), the interface above which the unit should be (black x) and the collision
    boundary ahead of each beam (red band: the next beam must stay out, ``f`` (K, n−1) of the
    pairs, f31 and f53 for three units); a legend names them. Returns the frame count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    log = result.log
    idx = np.linspace(0, len(log.t_s) - 1, frames).round().astype(int)
    lay = log.layout
    xa, xb, za = (1e3 * log.position[:, a] for a in (lay.xa, lay.xb, lay.za))
    rx, rz = 1e3 * log.ref_x, 1e3 * log.ref_z
    f = 1e3 * np.asarray(f, dtype=float)
    half = 1e3 * travel_m if travel_m is not None else max(float(np.abs(xb).max()), 1.0)
    pad_x = 0.15 * max(float(np.ptp(np.concatenate([xa.ravel(), rx.ravel()]))), 1e3) + half
    pad_z = 0.15 * max(float(np.ptp(np.concatenate([za.ravel(), rz.ravel()]))), 1e3)
    x_lim = (min(xa.min(), rx.min()) - pad_x, max(xa.max(), rx.max()) + pad_x)
    z_lim = (min(za.min(), rz.min()) - pad_z, max(za.max(), rz.max()) + pad_z)
    band = 0.02 * (z_lim[1] - z_lim[0])
    legend = [Line2D([], [], color="0.5", lw=2, label="beam (x = xa)"),
              Line2D([], [], color="C1", lw=3, label="slider (±travel)"),
              Line2D([], [], color="C0", marker="o", lw=0, label="unit"),
              Line2D([], [], color="k", marker="x", lw=0, label="interface"),
              Patch(color="red", alpha=0.3, label="collision boundary f ahead of a beam")]
    fig, ax = plt.subplots(figsize=(7, 7))
    writer = PillowWriter(fps=GIF_FPS)
    with AtomicBatch() as batch:
        tmp = batch.path(out)
        with writer.saving(fig, str(tmp), dpi=70):
            for k in idx:
                ax.clear()
                ax.set(xlim=x_lim, ylim=z_lim, xlabel="x [mm]", ylabel="z [mm]", aspect="equal",
                       title=f"{result.name}, seen from above: t = {log.t_s[k]:6.1f} s")
                row = f[min(k, len(f) - 1)]
                for i, fi in enumerate(row):   # the boundary ahead of beam i: beam i+1 must stay out
                    ax.fill_betweenx([za[k, i] - band, za[k, i] + band], xa[k, i], xa[k, i] + fi, color="red",
                                     alpha=0.3, lw=0)
                for i, u in enumerate(lay.units):
                    ax.axvline(xa[k, i], color="0.5", lw=2)
                    ax.plot([xa[k, i] - half, xa[k, i] + half], [za[k, i]] * 2, color="C1", lw=3)
                    ax.plot(xa[k, i] + xb[k, i], za[k, i], "o", color="C0", ms=7)
                    ax.plot(rx[k, i], rz[k, i], "x", color="k", ms=7)
                    ax.annotate(str(u), (xa[k, i] + xb[k, i], za[k, i]), xytext=(4, 4), textcoords="offset points")
                ax.legend(handles=legend, fontsize=7, loc="upper left")
                writer.grab_frame()
    plt.close(fig)
    return len(idx)


def write_comparison(results: dict[str, ControllerRun], metrics: dict[str, Metrics], out_dir: Path, verdict: str,
                     noise_mm: float = 0.0) -> None:
    """Write the comparison files (see the module docstring; ``report.html`` is
    :mod:`gravcomp.mpc.report`'s) into ``out_dir``; ``noise_mm``: :func:`verdicts`."""
    texts = {"comparison.json": json_text(comparison_dict(metrics), out_dir / "comparison.json"),
             "comparison.md": comparison_markdown(metrics, verdict, noise_mm)}
    write_outputs(out_dir, texts, _figures(results), dpi=90)
