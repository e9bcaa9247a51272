"""The check's gravity-compensation section: what the cables pull and what the arm's joints still
carry (:mod:`gravcomp.pipeline.tension`).

``report.json`` key ``gravity`` (SI; null, with ``gravity_unavailable`` saying why, when the URDF
has no inertias):

- ``weight_N``; ``cable_share``: ``{min, max}`` of Σ F / (m g), the share of the weight the cables
  carry (the base carries the rest); ``base_force_N``: ``{min, max}`` of m g − Σ F;
- ``tension_N``: per unit ``{min, max}``; ``tension_rate_N_s``: per unit the peak |dF/dt|;
  ``limits``: ``{tension_min_N, tension_max_N, tension_rate_max_N_s}``;
- ``joints``: per URDF joint ``{max_Nm, t_s, without_cables_max_Nm}``: the largest residual moment
  with the cables, when, and the largest without them;
- ``residual_share``: the largest residual moment with the cables over the largest without [-];
- ``windows``: ``[{unit, start_s, end_s, why, worst}]`` where a tension sits at ``tension_max_N``
  or changes faster than ``tension_rate_max_N_s`` (the check is then NOT FEASIBLE).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gravcomp.pipeline.envelope import envelope
from gravcomp.pipeline.tension import TensionPlan

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURES = ("tensions.png", "joint_moments.png")
"""The section's figures."""

CAPTIONS = {"tensions.png": "Each cable's planned tension and their sum against the arm's weight (dashed) and the "
                            "least tension (dotted): look for a tension at a limit or changing fast.",
            "joint_moments.png": "Each joint's moment under gravity without the cables (top) and with the planned "
                                 "tensions (bottom): what the cables leave to the joints."}
"""What to look at in each figure (the rehearsal's report.html shows them as captions)."""

UNAVAILABLE = "the URDF's links have no inertias: there is no weight to compensate"
"""Why the section is empty."""


def gravity_dict(plan: TensionPlan | None) -> dict[str, Any] | None:
    """The ``gravity`` key of ``report.json`` (module docstring); None without a plan."""
    if plan is None:
        return None
    share = plan.tension_N.sum(axis=1) / plan.weight_N
    rate = np.abs(plan.rate_N_s)
    joints = {}
    for j, name in enumerate(plan.joint_names):
        k = int(np.argmax(plan.residual_Nm[:, j]))
        joints[name] = {"max_Nm": float(plan.residual_Nm[k, j]), "t_s": float(plan.t_s[k]),
                        "without_cables_max_Nm": float(plan.gravity_Nm[:, j].max())}
    lim = plan.limits
    return {
        "weight_N": plan.weight_N,
        "cable_share": {"min": float(share.min()), "max": float(share.max())},
        "base_force_N": {"min": float(plan.base_force_N.min()), "max": float(plan.base_force_N.max())},
        "tension_N": {str(u): {"min": float(plan.tension_N[:, i].min()), "max": float(plan.tension_N[:, i].max())}
                      for i, u in enumerate(plan.units)},
        "tension_rate_N_s": {str(u): float(rate[:, i].max()) for i, u in enumerate(plan.units)},
        "limits": {"tension_min_N": lim.tension_min_N, "tension_max_N": lim.tension_max_N,
                   "tension_rate_max_N_s": lim.tension_rate_max_N_s},
        "joints": joints,
        "residual_share": float(plan.residual_Nm.max() / plan.gravity_Nm.max()) if plan.gravity_Nm.max() > 0 else 0.0,
        "windows": [{"unit": w.unit, "start_s": float(plan.t_s[w.start]), "end_s": float(plan.t_s[w.end - 1]),
                     "why": w.why, "worst": w.worst} for w in plan.windows()],
    }


def gravity_markdown(data: dict[str, Any] | None) -> list[str]:
    """The section's lines of ``report.md``."""
    lines = ["## Gravity compensation", ""]
    if data is None:
        return [*lines, f"Unavailable: {UNAVAILABLE}.", ""]
    lim = data["limits"]
    lines += [f"The cables carry {100 * data['cable_share']['min']:.1f}–{100 * data['cable_share']['max']:.1f} % of "
              f"the arm's {data['weight_N']:.1f} N; the base carries the rest, "
              f"{data['base_force_N']['min']:.1f}–{data['base_force_N']['max']:.1f} N. Tensions (limits "
              f"{lim['tension_min_N']:g}–{lim['tension_max_N']:g} N, rate ≤ {lim['tension_rate_max_N_s']:g} N/s):", "",
              "| unit | tension min | tension max | peak rate |", "|---|---|---|---|"]
    for u, t in data["tension_N"].items():
        lines.append(f"| {u} | {t['min']:.1f} N | {t['max']:.1f} N | {data['tension_rate_N_s'][u]:.1f} N/s |")
    lines += ["", f"The joints' static moments (the full 3-D moment each transmits): the largest with the cables is "
              f"{100 * data['residual_share']:.2f} % of the largest without.", "",
              "| joint | max with cables | at | max without |", "|---|---|---|---|"]
    for name, j in data["joints"].items():
        lines.append(f"| {name} | {j['max_Nm']:.1f} N·m | {j['t_s']:.2f} s | {j['without_cables_max_Nm']:.1f} N·m |")
    windows = data["windows"]
    lines.append("")
    if windows:
        lines += [f"Not feasible in {len(windows)} window(s):", "", "| unit | from [s] | to [s] | why | worst |",
                  "|---|---|---|---|---|"]
        for w in windows:
            unit = "N" if w["why"].startswith("at") else "N/s"
            lines.append(f"| {w['unit']} | {w['start_s']:.2f} | {w['end_s']:.2f} | {w['why']} | "
                         f"{w['worst']:.1f} {unit} |")
    else:
        lines.append("Every tension within its limits, below its rate limit, everywhere.")
    return [*lines, ""]


def gravity_figures(plan: TensionPlan | None) -> dict[str, Figure]:
    """``tensions.png`` (each cable's tension over time, its limits) and ``joint_moments.png`` (each
    joint's moment without and with the cables); none without a plan."""
    if plan is None:
        return {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, Figure] = {}
    t = plan.t_s
    fig, ax = plt.subplots(figsize=(11, 4))
    for i, u in enumerate(plan.units):
        ax.plot(*envelope(t, plan.tension_N[:, i]), lw=0.9, label=f"cable {u}")
    ax.plot(*envelope(t, plan.tension_N.sum(axis=1)), "k", lw=0.9, label="Σ cables")
    ax.axhline(plan.weight_N, color="k", ls="--", lw=0.8, label="arm weight")
    ax.axhline(plan.limits.tension_min_N, color="0.5", ls=":", lw=0.8, label="tension_min_N")
    ax.set(xlabel="t [s]", ylabel="tension [N]",
           title=f"Cable tensions (tension_max_N {plan.limits.tension_max_N:g} N, off the axis when far above)")
    ax.legend(fontsize=8, ncol=3, loc="upper right")
    fig.tight_layout()
    figs["tensions.png"] = fig
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for j, name in enumerate(plan.joint_names):
        axes[0].plot(*envelope(t, plan.gravity_Nm[:, j]), lw=0.8, label=name)
        axes[1].plot(*envelope(t, plan.residual_Nm[:, j]), lw=0.8, label=name)
    axes[0].set(ylabel="moment [N·m]", title="Joint moments under gravity: without the cables")
    axes[1].set(xlabel="t [s]", ylabel="moment [N·m]", title="with the planned tensions")
    for ax in axes:
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    figs["joint_moments.png"] = fig
    return figs
