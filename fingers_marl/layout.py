"""Where each part of a finger agent's observation sits: the one description every reader uses.

A finger agent's observation is its own sensor frame (raw counts, or counts minus its rest baseline
when the env grounds observations), then its actuated joints' positions, then their velocities.
The env builds observations with this layout; controllers, the stabilisation trials and the
hardware bridge read them through it, never by slicing offsets by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import SensorSpec


@dataclass(frozen=True)
class ObservationLayout:
    """One finger agent's observation: ``[frame | joint positions | joint velocities]``."""

    sensor: SensorSpec
    n_joints: int  # the finger's actuated joints
    grounded: bool = False  # the frame part is counts minus the finger's rest baseline

    # the places are cached: a hardware bridge composes an observation every sensor frame
    @cached_property
    def frame_len(self) -> int:
        return self.sensor.frame_len

    @cached_property
    def size(self) -> int:
        return self.frame_len + 2 * self.n_joints

    @cached_property
    def frame(self) -> slice:
        return slice(0, self.frame_len)

    @cached_property
    def joint_positions(self) -> slice:
        return slice(self.frame_len, self.frame_len + self.n_joints)

    @cached_property
    def joint_velocities(self) -> slice:
        return slice(self.frame_len + self.n_joints, self.size)

    @cached_property
    def joints(self) -> slice:
        """Positions then velocities."""
        return slice(self.frame_len, self.size)

    @cached_property
    def channels(self) -> dict[str, slice]:
        """Each sensor channel's place in the observation (the frame starts at 0)."""
        return dict(self.sensor.channel_slices)

    def check(self, observation: np.ndarray) -> np.ndarray:
        """``observation`` as an array of this layout's size, else an error that names both."""
        obs = np.asarray(observation)
        if obs.shape != (self.size,):
            raise FingersMarlError(f"observation has shape {obs.shape}; this finger's layout "
                                   f"({self.sensor.name}, {self.n_joints} joints) has ({self.size},)")
        return obs

    def frame_counts(self, observation: np.ndarray) -> np.ndarray:
        """The sensor frame: raw counts, or grounded counts when :attr:`grounded`."""
        return observation[self.frame]

    def joint_positions_rad(self, observation: np.ndarray) -> np.ndarray:
        return observation[self.joint_positions]

    def joint_velocities_rad_s(self, observation: np.ndarray) -> np.ndarray:
        return observation[self.joint_velocities]

    def compose(self, frame_counts: np.ndarray, joint_positions_rad: np.ndarray,
                joint_velocities_rad_s: np.ndarray) -> np.ndarray:
        """An observation from its parts (a hardware reading as the env would give it), float32."""
        obs = np.empty(self.size, dtype=np.float32)
        obs[self.frame] = frame_counts
        obs[self.joint_positions] = joint_positions_rad
        obs[self.joint_velocities] = joint_velocities_rad_s
        return obs
