"""One finger's reading at one sensor frame: what a driver hands over, the wire carries and an agent sees.

Its own module so the wire (:mod:`~fingers_marl.bridge.wire`) can build readings without importing
the simulated hand behind :mod:`~fingers_marl.bridge.drivers`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FingerReading:
    """One finger's view at one sensor frame: all a finger agent may see."""

    time_s: float  # the driver's clock at the frame
    frame_counts: np.ndarray  # raw sensor frame, shape (frame_len,), integer counts
    joint_positions_rad: np.ndarray  # the finger's actuated joints
    joint_velocities_rad_s: np.ndarray
    delivered: bool = True  # False: the sensor lost this frame (it repeats the last one) or is silent
