"""The ``spread`` baseline: the best worst margin, and what balance costs, in one row.

The units track the reference as the PID does (:mod:`gravcomp.mpc.pid`); the winch offsets hold the layout
that maximises the worst margin for three units (:mod:`gravcomp.pipeline.plan`): the outer winches at their
outward travel limits, the inner one centred, ``xb = (+B, 0, −B)``. It is a constant, so it costs
no QP and no speed, and for three units gives ``m* = B + min(d31, d53)`` at every sample; its
balance states are whatever that layout leaves. The safety layer stays active.

For four or more units the best offsets move with the arm and no constant reaches them; the
baseline then holds the best constant: every margin is one pair's gap plus offsets
(:meth:`gravcomp.pipeline.axes.UnitLayout.margin_offset_maps`), so a worst margin ≥ t at every
sample is the same difference constraints with each gap at its least over the campaign, solved
by :meth:`~gravcomp.pipeline.axes.UnitLayout.best_offsets` (outer winches outward, the inner ones
where the tightest moments need them). Where even the best constant layout does not keep the
clearance over the campaign, the offsets move within the safety layer's look-ahead as the PID's do.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.pid import PIDController, PIDGains
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.reference import Reference


class SpreadController(PIDController):
    """PID tracking with the offsets held at the best constant layout (``(+B, 0, −B)`` for three units)."""

    preset = "spread"

    def __init__(self, campaign: Campaign, reference: Reference, gains: PIDGains | None = None) -> None:
        self._held: np.ndarray | None = None
        self.xc = reference.position[:, :, 0]
        super().__init__(campaign, reference, gains)
        held = self.layout()
        worst = self.unit_layout.margins(self.xc - held, np.broadcast_to(held, self.xc.shape),
                                         self.safety.f[: len(self.xc)]).min()
        # four or more units: hold the layout where the look-ahead allows when it keeps the clearance
        # over the whole campaign; else (no constant layout does) move as the PID does
        self.keeps_layout = bool(worst >= campaign.controller.clearance_m)

    def layout(self) -> np.ndarray:
        """(n,) the offsets held [m]: ``(+B, 0, −B)`` for three units; for four or more, the
        constant offsets whose worst margin over the whole campaign is the largest (module
        docstring)."""
        if self._held is None:
            lay = self.unit_layout
            B = float(self.u_max[self.XB[0]])
            if lay.n_units <= 3:
                out = np.zeros(lay.n_units)
                out[0], out[-1] = B, -B
            else:
                # each margin depends on one pair's gap, so "≥ t at every sample" is "≥ t at that
                # pair's least gap": the per-sample best of the units spaced by the least gaps
                least = self.unit_layout.gaps(self.xc, self.safety.f[: len(self.xc)]).min(axis=0)
                spaced = np.concatenate([[0.0], np.cumsum(least)])
                out = lay.best_offsets(spaced, np.zeros(lay.n_units - 1), B)[1]
            self._held = out
        return self._held.copy()

    def start_offsets(self) -> np.ndarray:
        """The rig starts on the layout."""
        return self.layout()

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        return self.layout()
