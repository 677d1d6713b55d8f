"""Physics and sensors stepped together, and the sensors tared: the env's and the data collection's loop.

A rig puts one sensor on each of some fingertips of a world's hand. :meth:`SensorRig.step` advances
the world physics step by physics step and feeds each step's contact state to the sensors, which
deliver frames at their own rate; it also counts, per fingertip, the steps that slipped and sums the
normal force (ground truth, for rewards and labels, never for an observation). Taring comes from
rest frames (:meth:`SensorRig.rest_frames` on a world at rest, or frames the caller recorded) fitted
into a :class:`~fingers_marl.sensors.Grounding`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import BioTacArray, Grounding
from fingers_marl.world import World


@dataclass
class RigStep:
    """What one :meth:`SensorRig.step` saw (arrays reused by the next call: copy to keep them)."""

    frame: np.ndarray | None  # the newest frame the sensors delivered, (n_tips, frame_len) counts
    contact: ContactState  # the rig's fingertips after the last physics step
    slip_steps: np.ndarray  # (n_tips,) physics steps in which the tip slid (ground truth)
    normal_force_sum_n: np.ndarray  # (n_tips,) the tip's normal force summed over the steps


class SensorRig:
    """The sensors of ``rows`` (the world's fingertip rows, in order) stepped with ``world``."""

    def __init__(self, world: World, sensors: BioTacArray, rows: list[int] | np.ndarray) -> None:
        rows = np.asarray(rows, dtype=int)
        if rows.shape != (sensors.n_sensors,):
            raise FingersMarlError(f"rows={rows.tolist()!r} is not allowed; it needs one fingertip row per "
                                   f"sensor ({sensors.n_sensors})")
        self.world, self.sensors = world, sensors
        n_tips = len(world.hand.fingers) if world.hand is not None else 0
        # every tip in the hand's order: the world's contact state is the rig's, no copy
        self._rows = None if np.array_equal(rows, np.arange(n_tips)) else rows
        self._slip = np.zeros(len(rows))
        self._force = np.zeros(len(rows))

    @property
    def dt_s(self) -> float:
        return self.world.settings.dt_s

    def tips(self, contact: ContactState) -> ContactState:
        """The rig's fingertips of a whole hand's contact state."""
        return contact if self._rows is None else contact.select(self._rows)

    def step(self, n_steps: int) -> RigStep:
        """``n_steps`` physics steps, each followed by a sensor step."""
        world, sensors, dt = self.world, self.sensors, self.dt_s
        slip, force = self._slip, self._force
        slip[:] = 0.0
        force[:] = 0.0
        frame = None
        contact = None
        for _ in range(n_steps):
            contact = self.tips(world.step(1))
            new = sensors.step(contact, dt)
            if new is not None:
                frame = new
            slip += contact.slip
            force += contact.normal_force_n
        if contact is None:
            raise FingersMarlError(f"n_steps={n_steps!r} is not allowed; it must be an integer >= 1")
        return RigStep(frame, contact, slip, force)

    def rest_frames(self, seconds: float) -> np.ndarray:
        """The sensors alone for ``seconds`` touching nothing (the world is not stepped): the frames
        a sensor gives before it touches the object, to tare it on."""
        empty = ContactState.empty(self.sensors.n_sensors)
        frames = [f for f in (self.sensors.step(empty, self.dt_s) for _ in range(round(seconds / self.dt_s)))
                  if f is not None]
        if not frames:
            raise FingersMarlError(f"seconds={seconds!r} is too short for one sensor frame")
        return np.stack(frames)

    def hold(self, seconds: float, frame: np.ndarray) -> np.ndarray:
        """The sensors alone for ``seconds`` on the world's present contact (the world is not
        stepped), so that their lags and high-passes settle on a held grasp; the newest frame
        (``frame`` if none came)."""
        held = self.tips(self.world.contact_state)
        for _ in range(round(seconds / self.dt_s)):
            new = self.sensors.step(held, self.dt_s)
            if new is not None:
                frame = new
        return frame

    def tare(self, rest_frames: np.ndarray) -> Grounding:
        """Each sensor's baseline from its rest frames."""
        return Grounding.fit(self.sensors.spec, rest_frames)
