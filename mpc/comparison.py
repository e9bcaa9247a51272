"""Side by side: the MPC and the paper's baselines on the same reference and plant (§4.3).

Writes into the rehearsal's directory, next to each controller's own folder:

- ``comparison.json``: each controller's name → the same keys as its ``metrics.json``;
- ``comparison.md``: the paper's Table 4 layout (max and std of the tracking error per trajectory
  [mm], one column per controller), the same for states 7–11, the minimum margins, and where the
  MPC does not win;
- ``fig15_error_x_compared.png``, ``fig16_error_z_compared.png``, ``fig19_states_7_9_compared.png``,
  ``fig20_states_10_11_compared.png``, ``inputs_compared.png``;
- ``report.html``: one self-contained page (figures embedded) with the feasibility verdict, the
  tables and every figure, readable offline;
- with ``animate``: ``topview.gif``, the rig seen from above over the campaign.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.mpc.rehearsal import ControllerRun
from gravcomp.pipeline.axes import MARGINS, UNITS, XA, XB, ZA
from gravcomp.pipeline.files import AtomicBatch, json_text, write_outputs

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURES = ("fig15_error_x_compared.png", "fig16_error_z_compared.png", "fig19_states_7_9_compared.png",
           "fig20_states_10_11_compared.png", "inputs_compared.png")

GIF_FRAMES = 200
"""Frames of the top-view animation over the whole campaign (time-compressed)."""

GIF_FPS = 20


def comparison_dict(metrics: dict[str, dict]) -> dict[str, dict]:
    """``comparison.json``: name → metrics (the same keys as each ``metrics.json``)."""
    return {name: m for name, m in metrics.items()}


def _table(rows: list[str], names: list[str], cell) -> list[str]:
    out = ["| | " + " | ".join(f"{n} max" for n in names) + " | " + " | ".join(f"{n} std" for n in names) + " |",
           "|---|" + "---|" * (2 * len(names))]
    for r in rows:
        out.append(f"| {r} | " + " | ".join(cell(n, r, "max") for n in names) + " | "
                   + " | ".join(cell(n, r, "std") for n in names) + " |")
    return out


def verdicts(metrics: dict[str, dict]) -> list[str]:
    """Plain statements of where the MPC wins and where it does not."""
    if "mpc" not in metrics:
        return []
    mpc = metrics["mpc"]
    lines = [f"PROTECTIVE STOP: {n} stopped at {m['protective_stop']['t_s']:.2f} s ({m['protective_stop']['reason']}); "
             f"a run cut short is a failed run and is not ranked." for n, m in metrics.items() if m["protective_stop"]]
    if mpc["protective_stop"]:
        return lines
    for other in (n for n in metrics if n != "mpc" and not metrics[n]["protective_stop"]):
        m = metrics[other]
        lost = []
        if min(mpc["min_margin_mm"].values()) <= min(m["min_margin_mm"].values()):
            lost.append("worst margin")
        if mpc["margin_efficiency"]["share_95"] < m["margin_efficiency"]["share_95"]:
            lost.append("margin efficiency (share of samples ≥ 95 % of the best)")
        for st in ("s10", "s11"):
            for k in ("max", "std"):
                if mpc["balance_mm"][st][k] >= m["balance_mm"][st][k]:
                    lost.append(f"balance {st} {k}")
        lines.append(f"The MPC does not beat {other} on: {', '.join(lost)}." if lost else
                     f"The MPC beats {other} on worst margin, margin efficiency and balance (max and std).")
        worse = [t for t, v in mpc["tracking_error_mm"].items() if v["max"] >= m["tracking_error_mm"][t]["max"]]
        if worse:
            lines.append(f"The MPC does not beat {other} on max tracking error in {', '.join(worse)}.")
        else:
            lines.append(f"The MPC beats {other} on max tracking error in every trajectory.")
        s_mpc = max(mpc["states_mm"][s]["std"] for s in ("s10", "s11"))
        s_oth = max(m["states_mm"][s]["std"] for s in ("s10", "s11"))
        rel = "closer to" if s_mpc < s_oth else "not closer to"
        lines.append(f"States 10–11 (balance): std up to {s_mpc:.1f} mm for the MPC against {s_oth:.1f} mm for "
                     f"{other} — the MPC keeps them {rel} zero.")
        if m["negative_margin_samples"] or mpc["negative_margin_samples"]:
            lines.append(f"Negative-margin samples: MPC {mpc['negative_margin_samples']}, {other} "
                         f"{m['negative_margin_samples']}.")
    return lines


def comparison_markdown(metrics: dict[str, dict], verdict: str) -> str:
    names = list(metrics)
    lines = ["# Comparison of controllers", "", f"Feasibility check: {verdict}", "",
             "Same reference, same plant, same initial state; the baselines keep the safety layer.", "",
             "## Tracking error [mm] (paper Table 4 layout)", ""]
    traj = list(next(iter(metrics.values()))["tracking_error_mm"])
    lines += _table(traj, names, lambda n, r, k: f"{metrics[n]['tracking_error_mm'][r][k]:.4f}")
    lines += ["", "## States 7–11 [mm]", ""]
    lines += _table([f"s{j}" for j in range(7, 12)], names, lambda n, r, k: f"{metrics[n]['states_mm'][r][k]:.1f}")
    lines += ["", "## Minimum margins [mm]", "", "| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for mg in MARGINS:
        lines.append(f"| {mg} | " + " | ".join(f"{metrics[n]['min_margin_mm'][mg]:.1f}" for n in names) + " |")
    lines.append("| negative samples | " + " | ".join(str(metrics[n]["negative_margin_samples"]) for n in names) + " |")
    lines.append("| safety corrections | " + " | ".join(str(metrics[n]["solver"]["safety_corrections"])
                                                        for n in names) + " |")
    lines.append("| margin efficiency min | " + " | ".join(f"{metrics[n]['margin_efficiency']['min']:.3f}"
                                                          for n in names) + " |")
    lines.append("| ≥ 95 % of best [%] | " + " | ".join(f"{100 * metrics[n]['margin_efficiency']['share_95']:.2f}"
                                                       for n in names) + " |")
    lines.append("| protective stop | " + " | ".join(
        "none" if not metrics[n]["protective_stop"] else f"{metrics[n]['protective_stop']['t_s']:.2f} s"
        for n in names) + " |")
    bound = next(iter(metrics.values())).get("balance_bound_mm")
    if bound is not None:
        lines.append(f"| balance bound [mm] | {bound:.1f} (no schedule within the winch limits holds max(|s10|, "
                     f"|s11|) lower) |" + " |" * (len(names) - 1))
    lines.append("| step p50 [ms] | " + " | ".join(f"{metrics[n]['step_time_ms']['p50']:.3f}" for n in names) + " |")
    lines += ["", "## Verdict", ""] + [f"- {v}" for v in verdicts(metrics)]
    return "\n".join(lines) + "\n"


def _figures(results: dict[str, ControllerRun]) -> dict[str, Figure]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, Figure] = {}

    def grid(name: str, title: str, ylabel: str, series) -> None:
        fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
        for i, ax in enumerate(axes):
            for ctl, res in results.items():
                ax.plot(res.log.t_s, series(res, i), lw=0.7, label=ctl)
            ax.set(ylabel=ylabel.format(u=UNITS[i]))
            ax.legend(fontsize=7, loc="upper right")
        axes[0].set_title(title)
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        figs[name] = fig

    grid("fig15_error_x_compared.png", "Tracking error in x (Figs. 15)", "xc{u} error [mm]",
         lambda r, i: 1e3 * r.log.error_x[:, i])
    grid("fig16_error_z_compared.png", "Tracking error in z (Figs. 16)", "zc{u} error [mm]",
         lambda r, i: 1e3 * r.log.error_z[:, i])
    grid("fig19_states_7_9_compared.png", "Winch offsets, states 7–9 (Fig. 19)", "xb{u} [mm]",
         lambda r, i: 1e3 * r.log.states[:, i])
    fig, axes = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    for j, ax in enumerate(axes):
        for ctl, res in results.items():
            ax.plot(res.log.t_s, 1e3 * res.log.states[:, 3 + j], lw=0.7, label=ctl)
        ax.set(ylabel=("s10 = a1 − a2", "s11 = b1 − b2")[j] + " [mm]")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title("Balance states 10–11 (Fig. 20)")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    figs["fig20_states_10_11_compared.png"] = fig
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    for ax, axes_idx, label in zip(axes, (XA, XB, ZA), ("xa", "xb", "za"), strict=True):
        for ctl, res in results.items():
            for a, u in zip(axes_idx, UNITS, strict=True):
                ax.plot(res.log.t_s, 1e3 * res.log.command[:, a], lw=0.6, label=f"{ctl} {label}{u}")
        ax.set(ylabel=f"{label} [mm]")
        ax.legend(fontsize=6, ncol=3, loc="upper right")
    axes[0].set_title("Inputs compared")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    figs["inputs_compared.png"] = fig
    return figs


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return buf.getvalue()


def report_html(metrics: dict[str, dict], verdict: str, images: dict[str, bytes]) -> str:
    """One self-contained page: verdict, tables, every figure as an embedded PNG."""
    md = comparison_markdown(metrics, verdict).splitlines()
    body = [f"<h1>gravcomp rehearsal</h1><p><b>Feasibility check:</b> {html.escape(verdict)}</p>"]
    table: list[str] = []

    def flush() -> None:
        if table:
            rows = [r.strip("|").split("|") for r in table if not set(r) <= set("|-")]
            head, *rest = rows
            body.append("<table><tr>" + "".join(f"<th>{html.escape(c.strip())}</th>" for c in head) + "</tr>"
                        + "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>"
                                  for r in rest) + "</table>")
            table.clear()

    for line in md[4:]:
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("- "):
            body.append(f"<p>{html.escape(line[2:])}</p>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    flush()
    body.append("<h2>Figures</h2>")
    for name, data in images.items():
        b64 = base64.b64encode(data).decode("ascii")
        body.append(f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{b64}">'
                    f"<figcaption>{html.escape(name)}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #999;padding:2px 6px;text-align:right}img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>gravcomp rehearsal</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def animate(result: ControllerRun, f31: np.ndarray, f53: np.ndarray, out: Path, frames: int = GIF_FRAMES) -> int:
    """A GIF of the top view (beams, sliders, units, interfaces, the boundaries f31 and f53) over
    the campaign, ``frames`` frames time-compressed; returns the frame count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    log = result.log
    idx = np.linspace(0, len(log.t_s) - 1, frames).round().astype(int)
    xa, xb, za = log.position[:, XA], log.position[:, XB], log.position[:, ZA]
    x_all = np.concatenate([xa.ravel(), log.ref_x.ravel()])
    z_all = np.concatenate([za.ravel(), log.ref_z.ravel()])
    fig, ax = plt.subplots(figsize=(6, 6))
    writer = PillowWriter(fps=GIF_FPS)
    pad = 0.8
    with AtomicBatch() as batch:
        tmp = batch.path(out)
        with writer.saving(fig, str(tmp), dpi=70):
            for k in idx:
                ax.clear()
                ax.set(xlim=(x_all.min() - pad, x_all.max() + pad), ylim=(z_all.min() - pad, z_all.max() + pad),
                       xlabel="x [m]", ylabel="z [m]", title=f"{result.name}  t = {log.t_s[k]:6.1f} s", aspect="equal")
                for i, u in enumerate(UNITS):
                    ax.axvline(xa[k, i], color="0.5", lw=2)                            # beam
                    ax.plot([xa[k, i] - 0.7, xa[k, i] + 0.7], [za[k, i]] * 2, color="C1", lw=3)   # slider
                    ax.plot(xa[k, i] + xb[k, i], za[k, i], "o", color="C0", ms=7)      # unit
                    ax.plot(log.ref_x[k, i], log.ref_z[k, i], "x", color="k", ms=7)    # interface
                    ax.annotate(str(u), (xa[k, i] + xb[k, i], za[k, i]), xytext=(4, 4), textcoords="offset points")
                for i, f in ((0, f31[k]), (1, f53[k])):   # the boundary ahead of beam i: beam i+1 must stay out
                    ax.fill_betweenx([za[k, i] - 0.05, za[k, i] + 0.05], xa[k, i], xa[k, i] + f, color="red", alpha=0.3)
                writer.grab_frame()
    plt.close(fig)
    return len(idx)


def write_comparison(results: dict[str, ControllerRun], metrics: dict[str, dict], out_dir: Path, verdict: str,
                     controller_figures: dict[str, Path]) -> None:
    """Write the comparison files (see the module docstring) into ``out_dir``."""
    figs = _figures(results)
    images = {name: _png(fig) for name, fig in figs.items()}
    for ctl, folder in controller_figures.items():
        for png in sorted(folder.glob("fig*.png")):
            images[f"{ctl}/{png.name}"] = png.read_bytes()
    texts = {"comparison.json": json_text(comparison_dict(metrics), out_dir / "comparison.json"),
             "comparison.md": comparison_markdown(metrics, verdict),
             "report.html": report_html(metrics, verdict, images)}
    write_outputs(out_dir, texts, figs, dpi=90)
