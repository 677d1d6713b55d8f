"""What every tactile finger controller of the project shares: a tip speed along the contact normal.

The paper's law, its variants (``release``, ``oracle``) and the classical pressure baseline all
command the same kind of motion: a signed speed of the fingertip along the contact normal ``N(x_t)``
the finger estimates from its own grounded tactile frame (positive presses into the contact,
negative backs off), mapped to the finger's own joints with its own kinematics. They differ only in
how they choose that speed, so :class:`TipSpeedFinger` holds the rest once: the observation layout,
the grounding on the baseline :meth:`~TipSpeedFinger.reset` gives, the normal estimate, the
kinematics and the joints' speed limits. A subclass implements :meth:`TipSpeedFinger.tip_speed_mps`.

Servo anti-windup. A velocity-commanded joint integrates its command into a position set-point
(:mod:`fingers_marl.world`, and any real velocity-controlled hand); a joint held at its torque limit
by the object does not follow, and its set-point runs ahead. That lead is no force (the motor is
already at its limit), but every later back-off must first unwind it: after the law had pressed an
Allegro index finger against a pinned box for 0.3 s, its proximal joint led by 0.0055 rad, and a
release backing off at 0.1..0.8 mm/s along the normal left the force at 4.5 N for over a second.
The lead grows even with the stalled joint commanded still: the finger's other joints, pressing on,
back-drive it. So each finger keeps its own estimate of the lead (its commands integrated, less the
motion its joint angles show); once a joint leads by more than :data:`MAX_SERVO_LEAD_RAD` the finger
draws that joint's set-point back to the bound and presses no further until its joints follow again
(backing off is never held back).
"""

from __future__ import annotations

import numpy as np

from fingers_marl.agents.kinematics import FingerKinematics
from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.errors import FingersMarlError
from fingers_marl.layout import ObservationLayout
from fingers_marl.sensors import SensorSpec, get_sensor_spec
from fingers_marl.sensors.normal import ContactNormalEstimator
from fingers_marl.spec.hands import FingerSpec

#: a joint whose own estimated set-point lead exceeds this is stalled (at its torque limit): it is
#: commanded no further that way. World's servo is stiff: the Allegro index finger pressing a pinned
#: box from 1 to 4 N led by 1e-4 rad at most while its joints followed, and its proximal joint by
#: 7e-4 rad 50 ms after it reached its torque limit; a stalled joint's lead beyond the bound is travel
#: a back-off must make before the force falls (assumption from that measurement: twice the first)
MAX_SERVO_LEAD_RAD = 2e-4

#: a joint command within this of zero (rad/s) presses neither way for the anti-windup: a joint whose
#: exact command is zero (the Wessling abduction pressing along the pad normal) gets rounding noise of
#: either sign, and its lead read in that sign decided stalls at random (17 of 119 recorded synthetic
#: runs differed between two ways of rounding the same law). The scales it sits between:
#:
#:   rounding noise of an exact zero command (recorded)                              ~1e-20 rad/s
#:   float64 eps x the largest command (2 mm/s tip speed over a 5 cm lever)           ~1e-17 rad/s
#:   this threshold                                                                    1e-9 rad/s
#:   the law's slowest press (beta exp(l_min) = 0.67 um/s over a 0.2 m lever)          3e-6 rad/s
#:
#: and in a 60 s run a command below it moves its set-point by less than 6e-8 rad, 3e-4 of
#: MAX_SERVO_LEAD_RAD, so its sign says nothing about a lead (assumption from that arithmetic)
NOISE_COMMAND_RAD_S = 1e-9


class TipSpeedFinger:
    """One finger's controller: its own observation in, its own joint velocities (rad/s) out.

    ``layout`` is where the frame and joints sit in the observation (by default the env's for this
    finger, ungrounded; a grounded layout is used as it is). Below ``contact_pdc_counts`` of grounded
    Pdc the finger takes its pad normal for ``N`` (the estimate needs a contact to read);
    ``damping_m`` is the damped least squares' damping from tip to joint velocities.
    """

    def __init__(self, finger: FingerSpec, *, damping_m: float, contact_pdc_counts: float,
                 layout: ObservationLayout | None = None, max_lead_rad: float = MAX_SERVO_LEAD_RAD) -> None:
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
        self.normal_estimator = ContactNormalEstimator(self.spec)
        self.damping_m = damping_m
        self.contact_pdc_counts = contact_pdc_counts
        self.frame_period_s = 1.0 / self.spec.frame_rate_hz
        self._limits = [float(j.max_velocity_rad_s) for j in finger.actuated_joints]
        self._pdc = self.spec.channel_slices["pdc"].start
        self.max_lead_rad = max_lead_rad
        # the layout's places and this finger's frame buffers, made once (act runs at the frame rate)
        self._frame_part, self._q_part = lay.frame, lay.joint_positions
        self._frame_counts, self._grounded = np.zeros(lay.frame_len), np.zeros(lay.frame_len)
        self._baseline: np.ndarray | None = None
        #: per joint: the set-point's estimated lead over the measured angle (rad), the last command
        #: and the angles it was given at (plain floats: a handful per joint per frame)
        self._lead = [0.0] * n
        self.stalled = False  # a joint ran past the lead bound: no pressing until they all follow
        self._command = [0.0] * n
        self._q: list[float] | None = None
        #: the last frame's grounded Pdc (counts) and commanded tip speed (m/s, > 0 presses)
        self.grounded_pdc = 0.0
        self.tip_speed = 0.0

    @property
    def lead_rad(self) -> np.ndarray:
        """Per joint: the set-point's estimated lead over the measured angle (rad)."""
        return np.array(self._lead)

    def reset(self, baseline_counts: np.ndarray) -> None:
        """A new episode with this finger's own rest baseline (its grounding)."""
        baseline = np.asarray(baseline_counts, dtype=float)
        if baseline.shape != (self.spec.frame_len,):
            raise FingersMarlError(f"baseline_counts has shape {baseline.shape}; {self.spec.name} frames "
                                   f"have {self.spec.frame_len} values")
        self._baseline = baseline
        n = len(self._lead)
        self._lead = [0.0] * n
        self.stalled = False
        self._command = [0.0] * n
        self._q = None
        self.grounded_pdc = 0.0
        self.tip_speed = 0.0
        self.start_episode(baseline)

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        """A subclass's own reset (its state back to the episode's start)."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Joint velocities (rad/s) for this frame, within the joints' limits.

        The frame and its grounding go to :meth:`tip_speed_mps` in this finger's own buffers, valid for
        the call (copy them to keep them); the joints' part runs on plain floats and the compiled
        kinematics chain."""
        if self._baseline is None:
            raise FingersMarlError("call reset(baseline_counts) before act(): the controller grounds "
                                   "its frames")
        frame_counts, grounded = self._frame_counts, self._grounded
        if self.layout.grounded:
            grounded[:] = observation[self._frame_part]
            np.add(grounded, self._baseline, out=frame_counts)
        else:
            frame_counts[:] = observation[self._frame_part]
            np.subtract(frame_counts, self._baseline, out=grounded)
        q = observation[self._q_part].tolist()
        self.grounded_pdc = grounded.item(self._pdc)
        speed = self.tip_speed = float(self.tip_speed_mps(frame_counts, grounded))
        normal = (self.normal_estimator.estimate(grounded)
                  if self.grounded_pdc > self.contact_pdc_counts else PAD_NORMAL_TIP)
        qdot = self.kinematics.velocities(q, normal, speed, self.damping_m)
        return np.array(self._without_windup(qdot, q, speed))

    def _without_windup(self, qdot: list[float], q: list[float], speed_mps: float) -> list[float]:
        """``qdot`` within the joints' speed limits and without servo windup. The lead estimate advances
        by the last command and the motion since, and is read in each joint's pressing direction (the
        sign its command takes for a press; none for a command within :data:`NOISE_COMMAND_RAD_S` of
        zero). A joint past ``max_lead_rad`` ahead has its set-point drawn back to the bound and stalls
        the finger: it presses no further (its other joints would only back-drive the stalled one)
        until every joint leads by less than half the bound again. A joint that lags more than the
        bound behind (a back-off unwinding a lead the finger did not know of, such as the grasp's own
        closing left) is left to go on; its estimate is clipped to the bound. One pass per joint on
        plain floats (the law's per-frame call)."""
        period, bound, noise = self.frame_period_s, self.max_lead_rad, NOISE_COMMAND_RAD_S
        previous, self._q = self._q, q
        speed_sign = _sign(speed_mps)
        commands, leads, aheads, over = [], [], [], []
        for j, v in enumerate(qdot):
            limit = self._limits[j]
            v = min(max(v, -limit), limit)
            lead = self._lead[j]
            if previous is not None:
                lead += self._command[j] * period - (q[j] - previous[j])
            pressing = 0.0 if -noise <= v <= noise else _sign(v) * speed_sign  # +1 where v presses
            ahead = lead * pressing
            if ahead > bound:  # over the bound: draw the set-point back to it
                over.append(j)
                v = min(max(-(lead - pressing * bound) / period, -limit), limit)
            elif ahead < -bound:
                lead = -pressing * bound
            aheads.append(ahead)
            commands.append(v)
            leads.append(lead)
        if over:
            self.stalled = True
        elif self.stalled and max(aheads) < bound / 2:
            self.stalled = False
        if self.stalled and speed_mps > 0:  # no pressing: only the joints drawn back move
            commands = [v if j in over else 0.0 for j, v in enumerate(commands)]
        self._lead, self._command = leads, commands
        return commands


def _sign(x: float) -> float:
    """``np.sign`` of one float: 1, -1, 0, or NaN for NaN."""
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0 if x == 0 else x
