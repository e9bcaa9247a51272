"""``report.html``: the one page a test director reads, self-contained and readable offline.

Its order is the director's: the verdict first (is the campaign feasible, did every run finish,
did anything collide, which controller wins and where it does not), then a table of contents, the
check and the plan, each controller (its figures, step times, solver counts, protective stop),
the faults, the comparison, the animation when one was made, and the provenance (the campaign's
file and hash, the URDF's and keyframes', the gravcomp version). Every figure is embedded with a
caption that says what to look at (the captions live beside the figures:
:data:`gravcomp.mpc.outputs.CAPTIONS`, :data:`gravcomp.mpc.comparison.CAPTIONS`,
:data:`gravcomp.pipeline.feasibility_report.CAPTIONS`, …).

Step times beyond the control period are flagged: such a controller could not run on the rig in
real time. Differences smaller than the plant's noise (:func:`noise_floor_mm`) are not called wins
(:func:`gravcomp.mpc.comparison.verdicts`).
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.mpc.metrics import Metrics
from gravcomp.mpc.supervisor import NOISE_SIGMAS
from gravcomp.pipeline.campaign import Campaign, Fault

if TYPE_CHECKING:
    from gravcomp.mpc.rehearsal import ControllerRun
    from gravcomp.mpc.workflow import Check

VERDICT_ID = "verdict"
"""The ``id`` of the verdict's section (the first thing on the page)."""


@dataclass(frozen=True)
class ReportFigure:
    """One embedded image: ``path`` relative to the rehearsal's folder (``mpc/fig13_error_x.png``),
    its bytes, what to look at in it, and its MIME type."""

    path: str
    data: bytes
    caption: str
    mime: str = "image/png"


@dataclass(frozen=True)
class ReportTable:
    """A table: its title (may be empty), header and rows of cells."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class ReportSection:
    """One part of the page: an ``id`` for the contents, a title, paragraphs, tables and figures."""

    id: str
    title: str
    paragraphs: tuple[str, ...] = ()
    tables: tuple[ReportTable, ...] = ()
    figures: tuple[ReportFigure, ...] = ()
    flagged: tuple[str, ...] = field(default=())
    """Paragraphs shown as warnings (an overrun, a stop, a collision)."""


def noise_floor_mm(campaign: Campaign) -> float:
    """The smallest difference between two runs that is not the plant's noise [mm]:
    :data:`~gravcomp.mpc.supervisor.NOISE_SIGMAS` standard deviations of the rig's measurement
    noise plus its encoder resolution, and as many of the arm's measurement noise (the rig tracks
    the arm it measures)."""
    plant, arm = campaign.plant, campaign.arm
    return 1e3 * (NOISE_SIGMAS * plant.noise_std_m + plant.encoder_resolution_m
                  + NOISE_SIGMAS * arm.measurement_noise_m)


def overrun_line(name: str, metrics: Metrics, period_s: float, over: int) -> str | None:
    """The warning when a controller's step took longer than the period ``period_s`` [s] (``over``
    steps did); None when none did."""
    T_ms = 1e3 * period_s
    if metrics.step_time_ms.max <= T_ms:
        return None
    return (f"STEP-TIME OVERRUN: {name}'s step took up to {metrics.step_time_ms.max:.2f} ms, beyond the period "
            f"T = {T_ms:g} ms ({over} of {metrics.steps} steps); on the rig it would miss its deadline.")


def headline(check_verdict: str, metrics: Mapping[str, Metrics], wins: Sequence[str],
             overruns: Sequence[str], noise_mm: float = 0.0) -> tuple[list[str], bool]:
    """The verdict's lines and whether all is well: the check, every run complete, any collision,
    the winner (none where the next is within ``noise_mm`` [mm] of it) and where it does not win
    (``wins``: the comparison's statements), step overruns."""
    lines = [f"Check: {check_verdict}"]
    stopped = {n: m.protective_stop for n, m in metrics.items() if m.protective_stop is not None}
    if stopped:
        lines.append("NOT every run complete: " + "; ".join(
            f"{n} was stopped at {s.t_s:.2f} s ({s.reason})" for n, s in stopped.items()) + ".")
    else:
        lines.append(f"Every run complete: {', '.join(metrics)} ran the whole campaign "
                     f"({next(iter(metrics.values())).steps} steps each)." if metrics else "No run.")
    hit = {n: m for n, m in metrics.items() if m.negative_margin_samples}
    if hit:
        lines.append("COLLISION: " + "; ".join(f"{n}: {m.negative_margin_samples} samples with a negative margin "
                                                f"(worst {m.worst_margin_mm:.1f} mm)" for n, m in hit.items()) + ".")
    else:
        lines.append("No collision: no sample of any run has a negative margin on the rig's true positions.")
    ranked = sorted((n for n in metrics if n not in stopped and n not in hit),
                    key=lambda n: -metrics[n].worst_margin_mm)
    if ranked:
        best = ranked[0]
        top = metrics[best].worst_margin_mm
        tied = [n for n in ranked[1:] if top - metrics[n].worst_margin_mm <= noise_mm]
        others = ", ".join(f"{n} {metrics[n].worst_margin_mm:.1f} mm" for n in ranked[1:])
        lines.append(f"Largest worst margin: {best}, {top:.1f} mm" + (f" (against {others})" if others else "")
                     + (f"; {', '.join(tied)} within the plant's noise ({noise_mm:.4f} mm) of it: no winner."
                        if tied else "."))
    lines += list(wins)
    lines += list(overruns)
    ok = not stopped and not hit and not overruns and "NOT FEASIBLE" not in check_verdict
    return lines, ok


def provenance_rows(campaign: Campaign, version: str, faults: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """What the rehearsal was made from: each input's path and sha256, the faults, the version."""
    from gravcomp.pipeline.files import sha256_file

    rows: list[tuple[str, ...]] = [("campaign", campaign.name, ""),
                                   ("campaign file", str(campaign.path), campaign.sha256),
                                   ("URDF", str(campaign.urdf_path), sha256_file(campaign.urdf_path)),
                                   ("keyframes", str(campaign.keyframes_path), sha256_file(campaign.keyframes_path))]
    rows.append(("faults injected", ", ".join(faults) or "none", ""))
    rows.append(("gravcomp", version, ""))
    return tuple(rows)


STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em;color:#222}"
         "h1{margin:.4em 0 .1em}p.sub{color:#555;margin:0 0 .6em}"
         "section.verdict{border:2px solid;padding:.2em 1em;margin:.5em 0}section.verdict.ok{border-color:#2a7}"
         "section.verdict.bad{border-color:#c33}section.verdict li{margin:.2em 0}"
         "p.flag,li.flag{color:#a00;font-weight:bold}"
         "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #999;padding:2px 6px;text-align:right}"
         "td:first-child,th:first-child{text-align:left}img{max-width:100%}"
         "figure{margin:1em 0}figcaption{color:#333;font-size:.95em}nav ol{columns:2}")


def _table(table: ReportTable) -> str:
    esc = html.escape
    title = f"<h3>{esc(table.title)}</h3>" if table.title else ""
    head = "<tr>" + "".join(f"<th>{esc(c)}</th>" for c in table.header) + "</tr>"
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>" for row in table.rows)
    return f"{title}<table>{head}{body}</table>"


def _figure(fig: ReportFigure) -> str:
    esc = html.escape
    b64 = base64.b64encode(fig.data).decode("ascii")
    return (f'<figure><img alt="{esc(fig.path)}" src="data:{fig.mime};base64,{b64}">'
            f"<figcaption><b>{esc(fig.path)}</b>: {esc(fig.caption)}</figcaption></figure>")


def render(title: str, subtitle: str, verdict_lines: Sequence[str], ok: bool,
           sections: Sequence[ReportSection]) -> str:
    """The page: the title, the verdict (first screen), the contents, then every section."""
    esc = html.escape
    flag_words = ("NOT", "COLLISION", "OVERRUN", "PROTECTIVE")
    items = "".join(f'<li class="flag">{esc(v)}</li>' if any(w in v for w in flag_words) else f"<li>{esc(v)}</li>"
                    for v in verdict_lines)
    body = [f"<h1>{esc(title)}</h1><p class=\"sub\">{esc(subtitle)}</p>",
            f'<section id="{VERDICT_ID}" class="verdict {"ok" if ok else "bad"}"><h2>Verdict</h2><ul>{items}</ul>'
            "</section>",
            "<nav><h2>Contents</h2><ol>" + "".join(f'<li><a href="#{esc(s.id)}">{esc(s.title)}</a></li>'
                                                    for s in sections) + "</ol></nav>"]
    for s in sections:
        part = [f'<section id="{esc(s.id)}"><h2>{esc(s.title)}</h2>']
        part += [f'<p class="flag">{esc(p)}</p>' for p in s.flagged]
        part += [f"<p>{esc(p)}</p>" for p in s.paragraphs]
        part += [_table(t) for t in s.tables]
        part += [_figure(f) for f in s.figures]
        part.append("</section>")
        body.append("".join(part))
    return (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{esc(title)}</title>"
            f"<style>{STYLE}</style></head><body>{''.join(body)}</body></html>\n")


def _figures_of(folder: Path, prefix: str, captions: Mapping[str, str]) -> tuple[ReportFigure, ...]:
    """The figures of ``captions`` that ``folder`` holds, in the captions' order, named
    ``prefix/<file>`` (or ``<file>`` without a prefix)."""
    out = []
    for name, caption in captions.items():
        path = folder / name
        if path.is_file():
            mime = "image/gif" if name.endswith(".gif") else "image/png"
            out.append(ReportFigure(f"{prefix}/{name}" if prefix else name, path.read_bytes(), caption, mime))
    return tuple(out)


def _check_section(check: Check, verdict: str, folder: Path) -> ReportSection:
    from gravcomp.pipeline import feasibility_report, gravity_report, units_report
    from gravcomp.pipeline.feasibility import Feasibility
    from gravcomp.pipeline.feasibility_report import merged_windows, window_size

    paragraphs = [f"Verdict: {verdict}",
                  f"The best worst margin any offsets within the travel allow over the campaign: "
                  f"{1e3 * check.min_margin_m:.1f} mm (the bound every plan and controller is measured against)."]
    plan = check.plan
    if plan is not None:
        worst, bound = 1e3 * float(plan.margins.min()), 1e3 * float(plan.best_m.min())
        paragraphs.append(f"The plan's worst margin: {worst:.1f} mm, {bound - worst:.1f} mm below that bound "
                          f"({100 * (bound - worst) / bound:.1f} %)." if bound > 0 else
                          f"The plan's worst margin: {worst:.1f} mm.")
    else:
        paragraphs.append("No plan: the limits admit none over this reference; the controllers avoid on their own.")
    rows = tuple((f"{w.start_s:.2f}–{w.end_s:.2f}", w.constraint, window_size(w))
                 for w in merged_windows(list(check.windows)))
    tables = (ReportTable("Where the reference cannot be followed (each event once)",
                          ("window [s]", "constraint", "by"), rows),) if rows else ()
    captions = {**(feasibility_report.CAPTIONS if isinstance(check, Feasibility) else units_report.CAPTIONS),
                **gravity_report.CAPTIONS}
    return ReportSection("check", "Check and plan", tuple(paragraphs), tables, _figures_of(folder, "check", captions))


def _controller_section(name: str, run: ControllerRun, metrics: Metrics, period_s: float,
                        folder: Path) -> tuple[ReportSection, str | None]:
    from gravcomp.mpc.outputs import CAPTIONS

    C = run.log.controlled
    over = int(np.count_nonzero(run.log.step_ms[:C] > 1e3 * period_s))
    overrun = overrun_line(name, metrics, period_s, over)
    flagged = [overrun] if overrun else []
    stop = metrics.protective_stop
    if stop is not None:
        flagged.append(f"PROTECTIVE STOP at {stop.t_s:.2f} s: {stop.reason}. At rest at {stop.at_rest_t_s:.2f} s; "
                       f"the least true margin through the braking was {stop.min_margin_through_braking_mm:.1f} mm.")
    if metrics.negative_margin_samples:
        flagged.append(f"COLLISION: {metrics.negative_margin_samples} samples with a negative margin "
                       f"(worst {metrics.worst_margin_mm:.1f} mm).")
    s, t, sup = metrics.solver, metrics.step_time_ms, metrics.supervisor
    rows: tuple[tuple[str, ...], ...] = (
        ("steps under the controller", str(metrics.steps)),
        ("closed-loop wall time [s]", f"{metrics.wall_time_s:.1f}"),
        ("step time p50 / p99 / max [ms]", f"{t.p50:.3f} / {t.p99:.3f} / {t.max:.3f}"),
        (f"steps beyond the period T = {1e3 * period_s:g} ms", str(over)),
        ("fast path [%]", f"{100 * s.fast_path_share:.1f}"),
        (f"QP solves ({metrics.qp_solver})", str(s.qp_solves)),
        ("solver failures / fallbacks", f"{s.failures} / {s.fallbacks}"),
        ("safety-layer corrections (still unsafe)", f"{s.safety_corrections} ({s.unsafe_commands})"),
        ("steps braked by the stop guard", str(s.guard_braked_steps)),
        ("margin rows relaxed / dropped", f"{s.relaxed_margin_steps} / {s.margins_dropped_steps}"),
        ("correction yielded to the drives", str(s.correction_yielded_steps)),
        ("supervisor lag learnt / used at most [ms]",
         f"{'—' if sup.lag_learnt_s is None else f'{1e3 * sup.lag_learnt_s:.1f}'} / {1e3 * sup.lag_used_max_s:.1f}"),
    )
    margins = tuple((m, f"{v:.1f}") for m, v in metrics.min_margin_mm.items())
    section = ReportSection(
        f"controller-{name}", f"Controller {name} (preset {metrics.preset})",
        (f"{metrics.steps} steps; the least true margin {metrics.worst_margin_mm:.1f} mm.",),
        (ReportTable("Steps, solver and supervisor", ("", "value"), rows),
         ReportTable("Least margin on the true positions [mm]", ("margin", "min"), margins)),
        _figures_of(folder / name, name, CAPTIONS), tuple(flagged))
    return section, overrun


def _faults_section(metrics: Mapping[str, Metrics]) -> ReportSection | None:
    rows = tuple((n, f.name, f"{f.start_s:g}–{f.end_s:g}", f.what_happened, f"{f.worst_margin_mm:.1f}",
                  str(f.negative_margin_samples), f"{f.tracking_error_during_mm:.3f}",
                  f"{f.tracking_error_after_mm:.3f}", "—" if f.recovery_time_s is None else f"{f.recovery_time_s:.2f}")
                 for n, m in metrics.items() for f in m.faults)
    if not rows:
        return None
    header = ("controller", "fault", "window [s]", "what happened", "worst margin [mm]", "negative samples",
              "error during [mm]", "error after [mm]", "recovery [s]")
    return ReportSection("faults", "Faults", ("Worst margin and negative samples over the whole run; recovery: "
                                              "until every unit's error stays below 0.1 mm for 1 s.",),
                         (ReportTable("", header, rows),))


def rehearsal_report(campaign: Campaign, check: Check, verdict: str, runs: Mapping[str, ControllerRun],
                     metrics: Mapping[str, Metrics], folder: Path, faults: Sequence[Fault], version: str) -> str:
    """``report.html`` of a rehearsal whose outputs (``check/``, one folder per controller, the
    comparison's figures, ``topview.gif`` when made) are in ``folder``."""
    from gravcomp.mpc.comparison import CAPTIONS, INTRO, comparison_sections

    noise = noise_floor_mm(campaign)
    period = campaign.rig.period_s
    sections = [_check_section(check, verdict, folder / "check")]
    overruns = []
    for name, run in runs.items():
        section, overrun = _controller_section(name, run, metrics[name], period, folder)
        sections.append(section)
        if overrun:
            overruns.append(overrun)
    faults_part = _faults_section(metrics)
    if faults_part is not None:
        sections.append(faults_part)
    parts = comparison_sections(dict(metrics), noise)
    wins = next((p.statements for p in parts if p.title == "Verdict"), ())
    tables = tuple(ReportTable(p.title, p.header, p.rows) for p in parts if p.header)
    statements = tuple(st for p in parts for st in p.statements)
    comparison_captions = {k: v for k, v in CAPTIONS.items() if not k.endswith(".gif")}
    sections.append(ReportSection("comparison", "Comparison", (INTRO, *statements,
                                  f"Differences of at most {noise:.4f} mm (the plant's noise) are not wins."),
                                  tables, _figures_of(folder, "", comparison_captions)))
    gif = tuple(g for name in runs for g in _figures_of(folder / name, name, {"topview.gif": CAPTIONS["topview.gif"]}))
    if gif:
        sections.append(ReportSection("animation", "Top view, animated", (), (), gif))
    fault_names = [f"{f.name} {f.start_s:g}–{f.end_s:g} s" for f in faults]
    sections.append(ReportSection("provenance", "Provenance", (), (
        ReportTable("", ("input", "path or value", "sha256"), provenance_rows(campaign, version, fault_names)),)))
    lines, ok = headline(verdict, metrics, [w for w in wins if not w.startswith("PROTECTIVE STOP")], overruns, noise)
    subtitle = f"campaign {campaign.name} · {campaign.path.name} · sha256 {campaign.sha256[:12]} · gravcomp {version}"
    return render(f"Rehearsal: {campaign.name}", subtitle, lines, ok, sections)
