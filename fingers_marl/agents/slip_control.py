"""The paper's slip-predictive control law, one instance per finger (Force adjustment, Veiga & Peters).

Each finger keeps one number, a sufficient statistic of its past (predicted) slip:

    l_{t+1} = l_t + s_slip      if the predictor says slip at t + tau_f,
              l_t - s_noslip    if it says contact (no slip),
              l_t               if it says no contact,

and moves its tip along the contact normal it estimates from its own tactile frame:

    qdot_t = beta N(x_t) exp(alpha l_t)     (here: a tip speed beta exp(alpha l_t) along N(x_t),
                                             mapped to its own joints with its own kinematics)

exp() is never negative, so the law only presses: the force ratchets up while slip is predicted and
the motion fades to a jitter about zero once it is not. The finger uses nothing but its own sensor
frame, its own joint angles and its own kinematic model; the fingers interact only through the object.
The paper gives no values for s_slip, s_noslip, alpha, beta: the defaults below are assumptions,
chosen so that a finger that predicts no slip creeps at 0.1 mm/s or less (1 N/s on a 1e4 N/m
fingertip, falling toward zero), and three predicted slips in a row raise that to the cap, 2 mm/s
(20 N/s). Those steps are per BioTac frame (100 Hz); a sensor that frames faster takes
proportionally smaller steps (the BioTac SP at 1 kHz a tenth), so l moves at the same rate per
second on either hand. (With the same steps per frame at 1 kHz, l reached its cap 5 ms into a
predicted slip, and on the Wessling five-finger cup the fingers' presses pushed the compliant cup
along, which kept the prediction at slip until it fell.) The cap was 15 mm/s (l_max 5) until the
paper's grips were swept under taps of 1 m g (``benchmarks/stabilization_paper_grips.py --human
pulse``, 2 seeds): at 15 mm/s the pressing fingers pushed the Allegro 4-finger box off its ring
finger (slip in 22.5 % of the frames; ``hold``: none) and success was 0.80 against ``hold``'s 0.85;
at 2 mm/s no finger lost contact, success 0.85 and the weakest finger's median margin 4.16 against
3.84 (``hold`` 2.27), the single-finger pins still pressing to 2.8..3.3 times their least force.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.kinematics import FingerKinematics
from fingers_marl.agents.predictors import SlipPredictor
from fingers_marl.constants import CONTACT, CONTACT_THRESHOLD_COUNTS, NO_CONTACT, PAD_NORMAL_TIP, SLIP
from fingers_marl.errors import FingersMarlError
from fingers_marl.layout import ObservationLayout
from fingers_marl.sensors import estimate_contact_normal, get_sensor_spec
from fingers_marl.spec.hands import FingerSpec


@dataclass(frozen=True)
class ControlLaw:
    """Parameters of the law (assumptions: the paper states the law but not its constants)."""

    s_slip: float = 1.0  # added to l per frame with predicted slip
    s_noslip: float = 0.1  # taken from l per frame with predicted contact
    alpha: float = 1.0  # 1 / units of l
    beta_mps: float = 1e-4  # tip speed along N at l = 0: 0.1 mm/s
    l_min: float = -5.0  # exp(-5) beta = 0.7 um/s: the "jitter around zero" of the paper
    l_max: float = 3.0  # exp(3) beta = 2 mm/s at most (see the module docstring)
    damping_m: float = 0.01  # damped least squares from tip to joint velocities
    #: a grounded frame is a contact, for the normal estimate, above this Pdc
    contact_pdc_counts: float = CONTACT_THRESHOLD_COUNTS
    #: the frame rate s_slip and s_noslip are steps for (the BioTac's, docs/sources.md section 2)
    frame_rate_hz: float = 100.0

    def __post_init__(self) -> None:
        for name in ("s_slip", "s_noslip", "alpha", "beta_mps", "damping_m", "frame_rate_hz"):
            if not getattr(self, name) > 0:
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; it must be > 0")
        if not self.l_min < self.l_max:
            raise FingersMarlError(f"l_min={self.l_min!r} must be below l_max={self.l_max!r}")

    def for_frame_rate(self, frame_rate_hz: float) -> ControlLaw:
        """The same law for frames at ``frame_rate_hz``: steps scaled so l's rate per second stays."""
        scale = self.frame_rate_hz / frame_rate_hz
        return replace(self, s_slip=self.s_slip * scale, s_noslip=self.s_noslip * scale,
                       frame_rate_hz=frame_rate_hz)

    def update(self, l_value: float, label: int) -> float:
        """The statistic after one prediction."""
        if label == SLIP:
            l_value += self.s_slip
        elif label == CONTACT:
            l_value -= self.s_noslip
        elif label != NO_CONTACT:
            raise FingersMarlError(f"label={label!r} is not allowed; codes are 0, 1, 2")
        return min(max(l_value, self.l_min), self.l_max)

    def speed_mps(self, l_value: float) -> float:
        return self.beta_mps * float(np.exp(self.alpha * l_value))


class SlipPredictiveFinger:
    """One finger's controller: its own observation (raw frame, own joint angles) in, its own joint
    velocities out. ``layout`` is where those sit in the observation (by default the env's for this
    finger, ungrounded: the law grounds frames itself, on the baseline :meth:`reset` gives)."""

    def __init__(self, finger: FingerSpec, predictor: SlipPredictor, law: ControlLaw | None = None,
                 *, backend: str = "onnx", layout: ObservationLayout | None = None) -> None:
        sensor = predictor.sensor
        if sensor != finger.tip.sensor:
            raise FingersMarlError(f"predictor for sensor {sensor!r} cannot drive finger {finger.name!r}, "
                                   f"which carries a {finger.tip.sensor!r}")
        self.finger = finger
        self.predictor = predictor
        self.spec = get_sensor_spec(sensor)
        self.layout = layout or ObservationLayout(self.spec, len(finger.actuated_joints))
        lay, n = self.layout, len(finger.actuated_joints)
        if lay.grounded or lay.sensor.name != sensor or lay.n_joints != n:
            raise FingersMarlError(f"layout (sensor {lay.sensor.name!r}, {lay.n_joints} joints, "
                                   f"grounded={lay.grounded}) is not allowed for finger {finger.name!r}: the "
                                   f"law needs raw {sensor!r} frames and {n} joints")
        self.law = (law or ControlLaw()).for_frame_rate(self.spec.frame_rate_hz)
        self.kinematics = FingerKinematics(finger)
        self.backend = backend
        self._limits = np.array([j.max_velocity_rad_s for j in finger.actuated_joints])
        self._pdc = self.spec.channel_slices["pdc"].start
        self._inference: FastSlipInference | None = None
        self._baseline: np.ndarray | None = None
        self.l_value = 0.0
        self.last_label = NO_CONTACT

    def reset(self, baseline_counts: np.ndarray) -> None:
        """A new episode: this finger's own rest baseline (grounding), l back to 0."""
        baseline = np.asarray(baseline_counts, dtype=float)
        if baseline.shape != (self.spec.frame_len,):
            raise FingersMarlError(f"baseline_counts has shape {baseline.shape}; {self.spec.name} frames "
                                   f"have {self.spec.frame_len} values")
        self._baseline = baseline
        self._inference = FastSlipInference(self.predictor, baseline, backend=self.backend)
        self.l_value = 0.0
        self.last_label = NO_CONTACT

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Joint velocities (rad/s) for this frame, within the joints' limits."""
        if self._inference is None:
            raise FingersMarlError("call reset(baseline_counts) before act(): the law grounds its frames")
        frame_counts = self.layout.frame_counts(observation)
        joint_positions_rad = self.layout.joint_positions_rad(observation)
        label = self._inference.step(frame_counts)
        self.last_label = label
        self.l_value = self.law.update(self.l_value, label)
        grounded = np.asarray(frame_counts, dtype=float) - self._baseline
        normal = (estimate_contact_normal(grounded, self.spec)
                  if grounded[self._pdc] > self.law.contact_pdc_counts else PAD_NORMAL_TIP)
        speed = self.law.speed_mps(self.l_value)
        qdot = self.kinematics.joint_velocities_for(joint_positions_rad, normal, speed, self.law.damping_m)
        return np.clip(qdot, -self._limits, self._limits)
