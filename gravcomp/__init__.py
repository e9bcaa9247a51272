"""gravcomp: ground testing of space manipulators under an active multi-point suspension
gravity-compensation rig.

The workflow, as the ``gravcomp`` command runs it::

    import gravcomp

    campaign = gravcomp.load_campaign()                 # the embedded Table 2 campaign
    reference = gravcomp.build_reference(campaign)      # interface reference x_P, feed-forward u_P
    feasibility = gravcomp.check(campaign, reference)   # margins at best, the offset plan
    rehearsal = gravcomp.rehearse(campaign, ["mpc", "pid"], reference=reference,
                                  feasibility=feasibility)
    rehearsal.write("gravcomp-out")                     # the files ``gravcomp rehearse`` writes

A controller of your own needs only ``reset(positions_m)`` and ``step(measurement) -> command``
(:class:`Controller`; a :class:`Measurement` in, a :class:`Command` or the nine axis positions
[m] out): pass ``controllers={"mine": MyController(), "mpc": gravcomp.MPCController(...)}``.
A plant of your own implements :class:`PlantProtocol`; ``plant=`` takes a factory
``plant(campaign, initial_positions_m)`` that gives each controller its own.

The packages: :mod:`gravcomp.pipeline` (campaign, keyframes, reference, feasibility, plan),
:mod:`gravcomp.mpc` (model, controllers, plant, supervisor, rehearsal), :mod:`gravcomp.cli`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from gravcomp._version import __version__

if TYPE_CHECKING:
    from gravcomp.mpc.controller import MPCController
    from gravcomp.mpc.estimator import Estimator
    from gravcomp.mpc.interface import (
        CONTROLLERS,
        Command,
        Controller,
        ControllerDescription,
        Measurement,
        PlantProtocol,
        StepInfo,
    )
    from gravcomp.mpc.metrics import Metrics
    from gravcomp.mpc.pid import PIDController
    from gravcomp.mpc.plant import Plant
    from gravcomp.mpc.reactive import ReactiveController
    from gravcomp.mpc.rehearsal import ControllerRun, RehearsalLog
    from gravcomp.mpc.spread import SpreadController
    from gravcomp.mpc.workflow import Rehearsal, rehearse
    from gravcomp.pipeline.campaign import Campaign, Fault, parse_fault
    from gravcomp.pipeline.errors import GravcompError, InputError
    from gravcomp.pipeline.feasibility import Feasibility
    from gravcomp.pipeline.reference import Reference

_LAZY: dict[str, str] = {
    "MPCController": "gravcomp.mpc.controller",
    "Command": "gravcomp.mpc.interface",
    "Controller": "gravcomp.mpc.interface",
    "ControllerDescription": "gravcomp.mpc.interface",
    "Measurement": "gravcomp.mpc.interface",
    "PlantProtocol": "gravcomp.mpc.interface",
    "StepInfo": "gravcomp.mpc.interface",
    "PIDController": "gravcomp.mpc.pid",
    "Plant": "gravcomp.mpc.plant",
    "Estimator": "gravcomp.mpc.estimator",
    "ReactiveController": "gravcomp.mpc.reactive",
    "CONTROLLERS": "gravcomp.mpc.interface",
    "ControllerRun": "gravcomp.mpc.rehearsal",
    "RehearsalLog": "gravcomp.mpc.rehearsal",
    "SpreadController": "gravcomp.mpc.spread",
    "Rehearsal": "gravcomp.mpc.workflow",
    "Metrics": "gravcomp.mpc.metrics",
    "rehearse": "gravcomp.mpc.workflow",
    "Campaign": "gravcomp.pipeline.campaign",
    "Fault": "gravcomp.pipeline.campaign",
    "parse_fault": "gravcomp.pipeline.campaign",
    "GravcompError": "gravcomp.pipeline.errors",
    "InputError": "gravcomp.pipeline.errors",
    "Feasibility": "gravcomp.pipeline.feasibility",
    "Reference": "gravcomp.pipeline.reference",
}
"""Where each public name lives: imported on first use, so that ``import gravcomp`` (and the
command's start) stays light; Pinocchio and the solvers load with the first name that needs them."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gravcomp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "CONTROLLERS",
    "Campaign",
    "Command",
    "Controller",
    "ControllerDescription",
    "ControllerRun",
    "Estimator",
    "Fault",
    "Feasibility",
    "GravcompError",
    "InputError",
    "MPCController",
    "Measurement",
    "Metrics",
    "PIDController",
    "Plant",
    "PlantProtocol",
    "ReactiveController",
    "Reference",
    "Rehearsal",
    "RehearsalLog",
    "SpreadController",
    "StepInfo",
    "__version__",
    "build_reference",
    "check",
    "load_campaign",
    "parse_fault",
    "rehearse",
]


def load_campaign(path: str | Path | None = None) -> Campaign:
    """The campaign TOML at ``path``, validated (default: the embedded Table 2 campaign).

    Raises:
        InputError: the file, the row or key, and what was expected.
    """
    from gravcomp.pipeline.campaign import default_campaign_path
    from gravcomp.pipeline.campaign import load_campaign as load

    return load(default_campaign_path() if path is None else path)


def build_reference(campaign: Campaign, retime: str | None = None) -> Reference:
    """The campaign's keyframes turned into the rig's reference (interface positions, velocities,
    feed-forward), sampled at the rig period; ``retime``: ``keyframes`` or ``toppra`` (default:
    the campaign's ``[timing] mode``)."""
    from gravcomp.pipeline.reference import build_reference as build

    return build(campaign, retime)


def check(campaign: Campaign, reference: Reference | None = None) -> Feasibility:
    """Can the rig follow the reference (default: built from the campaign) without its mechanisms
    colliding: the best margin per sample, where not and by how much, and the offset plan."""
    from gravcomp.pipeline.feasibility import check_campaign
    from gravcomp.pipeline.reference import check_reference

    if reference is None:
        return check_campaign(campaign, build_reference(campaign))
    check_reference(reference, campaign, "reference")
    return check_campaign(campaign, reference)
