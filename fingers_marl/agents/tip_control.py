"""What every tactile finger controller of the project shares: a tip speed along the contact normal.

The paper's law, its variants (``release``, ``oracle``) and the classical pressure baseline all
command the same kind of motion: a signed speed of the fingertip along the contact normal ``N(x_t)``
the finger estimates from its own grounded tactile frame (positive presses into the contact,
negative backs off), mapped to the finger's own joints with its own kinematics. They differ only in
how they choose that speed, so :class:`TipSpeedFinger` holds the rest once: the observation layout,
the grounding on the baseline :meth:`~TipSpeedFinger.reset` gives, the normal estimate, the
kinematics and the joints' speed limits. A subclass implements :meth:`TipSpeedFinger.tip_speed_mps`.
"""

from __future__ import annotations

import numpy as np

from fingers_marl.agents.kinematics import FingerKinematics
from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.errors import FingersMarlError
from fingers_marl.layout import ObservationLayout
from fingers_marl.sensors import SensorSpec, estimate_contact_normal, get_sensor_spec
from fingers_marl.spec.hands import FingerSpec


class TipSpeedFinger:
    """One finger's controller: its own observation in, its own joint velocities (rad/s) out.

    ``layout`` is where the frame and joints sit in the observation (by default the env's for this
    finger, ungrounded; a grounded layout is used as it is). Below ``contact_pdc_counts`` of grounded
    Pdc the finger takes its pad normal for ``N`` (the estimate needs a contact to read);
    ``damping_m`` is the damped least squares' damping from tip to joint velocities.
    """

    def __init__(self, finger: FingerSpec, *, damping_m: float, contact_pdc_counts: float,
                 layout: ObservationLayout | None = None) -> None:
        self.finger = finger
        self.spec: SensorSpec = get_sensor_spec(finger.tip.sensor)
        n = len(finger.actuated_joints)
        self.layout = layout or ObservationLayout(self.spec, n)
        lay = self.layout
        if lay.sensor.name != self.spec.name or lay.n_joints != n:
            raise FingersMarlError(f"layout (sensor {lay.sensor.name!r}, {lay.n_joints} joints) is not "
                                   f"allowed for finger {finger.name!r}, which has a {self.spec.name!r} "
                                   f"and {n} actuated joints")
        self.kinematics = FingerKinematics(finger)
        self.damping_m = damping_m
        self.contact_pdc_counts = contact_pdc_counts
        self.frame_period_s = 1.0 / self.spec.frame_rate_hz
        self._limits = np.array([j.max_velocity_rad_s for j in finger.actuated_joints])
        self._pdc = self.spec.channel_slices["pdc"].start
        self._baseline: np.ndarray | None = None
        #: the last frame's grounded Pdc (counts) and commanded tip speed (m/s, > 0 presses)
        self.grounded_pdc = 0.0
        self.tip_speed = 0.0

    def reset(self, baseline_counts: np.ndarray) -> None:
        """A new episode with this finger's own rest baseline (its grounding)."""
        baseline = np.asarray(baseline_counts, dtype=float)
        if baseline.shape != (self.spec.frame_len,):
            raise FingersMarlError(f"baseline_counts has shape {baseline.shape}; {self.spec.name} frames "
                                   f"have {self.spec.frame_len} values")
        self._baseline = baseline
        self.grounded_pdc = 0.0
        self.tip_speed = 0.0
        self.start_episode(baseline)

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        """A subclass's own reset (its state back to the episode's start)."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Joint velocities (rad/s) for this frame, within the joints' limits."""
        if self._baseline is None:
            raise FingersMarlError("call reset(baseline_counts) before act(): the controller grounds "
                                   "its frames")
        frame_counts = np.asarray(self.layout.frame_counts(observation), dtype=float)
        joint_positions_rad = self.layout.joint_positions_rad(observation)
        if self.layout.grounded:
            grounded, frame_counts = frame_counts, frame_counts + self._baseline
        else:
            grounded = frame_counts - self._baseline
        self.grounded_pdc = float(grounded[self._pdc])
        speed = self.tip_speed = float(self.tip_speed_mps(frame_counts, grounded))
        normal = (estimate_contact_normal(grounded, self.spec)
                  if self.grounded_pdc > self.contact_pdc_counts else PAD_NORMAL_TIP)
        qdot = self.kinematics.joint_velocities_for(joint_positions_rad, normal, speed, self.damping_m)
        return np.clip(qdot, -self._limits, self._limits)

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        """This frame's tip speed along the contact normal (m/s; > 0 presses, < 0 backs off), from
        the raw frame and the same frame grounded."""
        raise NotImplementedError
