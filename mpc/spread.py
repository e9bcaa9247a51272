"""The ``spread`` baseline: the best worst margin, and what balance costs, in one row.

The units track the reference as the PID does (:mod:`gravcomp.mpc.pid`); the winch offsets hold the layout
that maximises the worst margin for three units (:mod:`gravcomp.pipeline.plan`): the outer winches at their
outward travel limits, the inner one centred, ``xb = (+B, 0, −B)``. It is a constant, so it costs no
QP and no speed, and gives ``m* = B + min(d31, d53)`` at every sample; its balance states are
whatever that layout leaves. The safety layer stays active.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.pid import PIDController
from gravcomp.pipeline.axes import XB


class SpreadController(PIDController):
    """PID tracking with the offsets held at ``(+B, 0, −B)``."""

    preset = "spread"

    def layout(self) -> np.ndarray:
        """(3,) the offsets held [m]: ``(+B, 0, −B)``."""
        B = float(self.u_max[XB[0]])
        return np.array([B, 0.0, -B])

    def start_offsets(self) -> np.ndarray:
        """The rig starts on the layout."""
        return self.layout()

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        return self.layout()
