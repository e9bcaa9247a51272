"""The ``spread`` baseline: the best worst margin, and what balance costs, in one row.

The units track the reference as the PID does (:mod:`gravcomp.mpc.pid`); the winch offsets hold the layout
that maximises the worst margin for three units (:mod:`gravcomp.pipeline.plan`): the outer winches at their
outward travel limits, the inner ones centred, ``xb = (+B, 0, …, 0, −B)``. It is a constant, so it
costs no QP and no speed, and for three units gives ``m* = B + min(d31, d53)`` at every sample (for
four or more units the best offsets move with the arm, and this layout is only a baseline); its
balance states are whatever that layout leaves. The safety layer stays active.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.pid import PIDController


class SpreadController(PIDController):
    """PID tracking with the offsets held at ``(+B, 0, …, 0, −B)``."""

    preset = "spread"

    def layout(self) -> np.ndarray:
        """(N,) the offsets held [m]: ``(+B, 0, …, 0, −B)``."""
        B = float(self.u_max[self.XB[0]])
        out = np.zeros(self.unit_layout.n_units)
        out[0], out[-1] = B, -B
        return out

    def start_offsets(self) -> np.ndarray:
        """The rig starts on the layout."""
        return self.layout()

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        return self.layout()
