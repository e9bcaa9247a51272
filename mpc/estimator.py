"""The one estimator every controller shares: where the axes are when some do not report.

A measurement may lack axes (a dropout, :class:`gravcomp.mpc.interface.Measurement` ``valid``).
Those axes are estimated by the rig's nominal response: the command issued one delay ago, ``D =
⌈τ/T⌉`` periods (at least one), is where a delayed, unit-gain axis is now. The estimator keeps the
last ``D`` commands sent and fills the missing axes from the oldest.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.interface import Measurement


class Estimator:
    """Command history and dropout handling for one controller.

    Args:
        delay_steps: the rig's delay D [periods]. positions_m: (3n,) the rig at rest [m] (the
            commands "sent" before the first).
    """

    def __init__(self, delay_steps: int, positions_m: np.ndarray) -> None:
        self.delay_steps = delay_steps
        self.reset(positions_m)

    def reset(self, positions_m: np.ndarray) -> None:
        """Forget the history: the rig at rest at ``positions_m`` (3n,) [m]."""
        self._sent = np.tile(np.asarray(positions_m, dtype=float).reshape(-1), (max(self.delay_steps, 1), 1))
        self._oldest = 0

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)

    @property
    def estimate(self) -> np.ndarray:
        """(3n,) where the axes are now by the nominal response [m]: the command sent D periods ago."""
        return self._sent[self._oldest]

    def positions(self, measurement: Measurement) -> tuple[np.ndarray, bool]:
        """(3n,) the positions [m], the axes that did not report replaced by :attr:`estimate`; and
        whether any was (the controller then runs on its estimate and says so)."""
        positions = np.asarray(measurement.positions_m, dtype=float)
        valid = measurement.valid
        if valid is None or bool(np.all(valid)):
            return positions, False
        return np.where(valid, positions, self.estimate), True
