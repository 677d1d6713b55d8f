"""The paper's slip-predictive control law and its variants, one instance per finger (Force adjustment).

Each finger keeps one number, a sufficient statistic of its past (predicted) slip:

    l_{t+1} = l_t + s_slip      if the predictor says slip at t + tau_f,
              l_t - s_noslip    if it says contact (no slip),
              l_t               if it says no contact,

and moves its tip along the contact normal it estimates from its own tactile frame:

    qdot_t = beta N(x_t) exp(alpha l_t)

exp() is never negative, so the law only presses: the force ratchets up while slip is predicted and
the motion fades to a jitter about zero once it is not. The finger uses nothing but its own sensor
frame, its own joint angles and its own kinematic model; the fingers interact only through the object.

Controllers here (``fingers_marl.agents.baselines.CONTROLLERS``):

- :class:`SlipPredictiveFinger` (``slip``): the law on the predictor's labels;
- :class:`ReleaseFinger` (``release``): the law, plus a slow back-off along N after a quiet spell
  with no predicted slip, down to a floor of grounded Pdc (:class:`ReleaseParameters`);
- :class:`OracleFinger` (``oracle``): the law on the simulator's true slip (ground truth: an upper
  bound for prediction, never on a real hand).

They share :class:`LawFinger` (the statistic and the speed) and, with the pressure baseline,
:class:`~fingers_marl.agents.tip_control.TipSpeedFinger` (the motion along N).

Deviations from the paper's equations (the paper gives the law's form, no constants; the defaults of
:class:`ControlLaw` are assumptions, chosen on the sweep below so that a finger that predicts no slip
creeps at 5 um/s or less, 0.05 N/s on a 1e4 N/m fingertip, a predicted slip takes it from there to
the cap in 20 ms, and its press fades within 30 ms once no slip is predicted, the paper's "the
velocity quickly goes to jittering around zero"):

1. ``qdot`` is a tip speed ``beta exp(alpha l)`` along ``N`` in the tip frame, mapped to the finger's
   joints by damped least squares (``damping_m``), not a joint-space ``N``: the paper leaves the
   mapping open, and ``N`` is estimated in the tip frame (the pad normal below the contact threshold).
2. The cap ``l <= l_max = 3`` (tip speed at most 2 mm/s, 20 N/s): the cap was 15 mm/s (l_max 5)
   until the paper's grips were swept under taps of 1 m g (``benchmarks/stabilization_paper_grips.py
   --human tap``, 2 seeds): at 15 mm/s the pressing fingers pushed the Allegro 4-finger box off its
   ring finger (slip in 22.5 % of the frames; ``hold``: none) and success was 0.80 against
   ``hold``'s 0.85; at 2 mm/s no finger lost contact, success 0.85 and the weakest finger's median
   margin 4.16 against 3.84 (``hold`` 2.27).
3. The floor ``l >= l_min = -3`` (5 um/s, the paper's "jitter around zero"): without it l falls by
   s_noslip every quiet frame, and a slip after a quiet second would take dozens of predicted slips
   before the press reached even beta.
4. The steps ``s_slip = 3`` and ``s_noslip = 1`` (per BioTac frame). They were 1 and 0.1 with
   ``l_min = -5`` until the quick preset's cells were swept (docs/results.md, "The law's steps";
   ``fingers-marl train`` models of the quick collection, 2 s trials of tap, push and pull). With
   them a finger climbed from its floor for 60 ms before it pressed at the cap, while the Wessling
   3-finger can was gone 126 ms after its slip began, and l fell at 10 per second once the slip
   stopped, so each predicted slip pressed on for 0.3 s (about 2 N a tap, where the taps' boxes
   did not slide at all). Over 18 trials of each Wessling 2- and 3-finger cell the new steps held
   the 3-finger can 12 times against 4, every other cell 18 of 18 as before, and the settled
   margin's median fell from 2.82 to 2.05. On eight more grips (1..5 fingers, both hands) they held
   as often or more under tap, push and pull (9 trials each), and as often under none, twist and
   random (6 each) but for one Allegro pin under ``random``.
5. s_slip and s_noslip are steps per BioTac frame (100 Hz); a sensor that frames faster takes
   proportionally smaller steps (:meth:`ControlLaw.for_frame_rate`; the BioTac SP at 1 kHz a tenth),
   so l moves at the same rate per second on either hand. With the same steps per frame at 1 kHz, l
   reached its cap 5 ms into a predicted slip, and on the Wessling five-finger cup the fingers'
   presses pushed the compliant cup along, which kept the prediction at slip until it fell.
6. A finger that has touched the object in the episode and then reads no contact takes that as
   slip (``ControlLaw.lost_contact_is_slip``); the paper's l holds without contact. Found on the
   paper preset's Allegro 4-finger ball (docs/results.md, "Who lets go"): the other fingers' presses
   pushed the ball off the middle finger, whose l then held at 2, so it crept at 0.74 mm/s while the
   ball moved away at 1.3 mm/s, and it ended the held trial at 0 N. Before a first contact (a finger
   still closing) no contact holds l, as in the paper.
7. A finger whose joint stalls at its torque limit presses no further
   (:mod:`~fingers_marl.agents.tip_control`, servo anti-windup): the paper's law has no such stop,
   and on a velocity-commanded hand its presses ran the stalled joint's set-point ahead (0.0055 rad
   on the Allegro pin), which a later back-off had to unwind before the force fell.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import SlipPredictor
from fingers_marl.agents.pressure import PDC_COUNTS_PER_N, PID, PIDGains
from fingers_marl.agents.tip_control import TipSpeedFinger
from fingers_marl.constants import CONTACT, CONTACT_THRESHOLD_COUNTS, NO_CONTACT, SLIP
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.layout import ObservationLayout
from fingers_marl.spec.hands import FingerSpec


@dataclass(frozen=True)
class ControlLaw:
    """Parameters of the law (assumptions: the paper states the law but not its constants)."""

    s_slip: float = 3.0  # added to l per frame with predicted slip (the module docstring, item 4)
    s_noslip: float = 1.0  # taken from l per frame with predicted contact
    alpha: float = 1.0  # 1 / units of l
    beta_mps: float = 1e-4  # tip speed along N at l = 0: 0.1 mm/s
    l_min: float = -3.0  # exp(-3) beta = 5 um/s: the "jitter around zero" of the paper
    l_max: float = 3.0  # exp(3) beta = 2 mm/s at most (see the module docstring)
    damping_m: float = 0.01  # damped least squares from tip to joint velocities
    #: a grounded frame is a contact, for the normal estimate, above this Pdc
    contact_pdc_counts: float = CONTACT_THRESHOLD_COUNTS
    #: the frame rate s_slip and s_noslip are steps for (the BioTac's, docs/sources.md section 2)
    frame_rate_hz: float = 100.0
    #: a finger that touched the object this episode takes a lost contact as slip and presses back
    #: toward it (the module docstring, item 6); False: the paper's form, l holds without contact
    lost_contact_is_slip: bool = True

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




@dataclass(frozen=True)
class ReleaseParameters:
    """When and how a ``release`` finger backs off (assumptions unless a comment names a source)."""

    #: no slip predicted for this long (contact predicted all along) starts the back-off: about four
    #: human slip reflexes (60..80 ms, docs/sources.md section 4), long enough that the taps of one
    #: disturbance (``tap``: short taps) do not each start one
    quiet_s: float = 0.3
    #: predicted slip counts only once the law's l holds this much of it (net, in seconds of
    #: predicted slip): l at most s_slip-per-second x this above its floor is quiet. A single slip
    #: label on the BioTac SP (1 ms) is noise (7 % of the thumb's frames on a box that does not
    #: slide, docs/results.md "The main job"), and each restarted a quiet spell counted on labels
    #: alone: the back-off never ran under the SP's taps. Half a BioTac frame (5 ms), so that one
    #: slip label of the 100 Hz BioTac still stops a release at once
    quiet_evidence_s: float = 0.005
    #: the back-off lowers a grounded-Pdc target at this rate from where it starts: 1 N/s at light
    #: contact (PDC_COUNTS_PER_N counts per newton), so a margin of 1 N comes back in a second
    rate_counts_per_s: float = PDC_COUNTS_PER_N
    #: never back off below this grounded Pdc: twice the contact threshold (docs/sources.md section 3,
    #: "contact if grounded Pdc > 8"), clear of the rest noise (Pdc std up to 2 counts, section 2), so
    #: the finger never lets go
    floor_pdc_counts: float = 2.0 * CONTACT_THRESHOLD_COUNTS
    #: the loop that follows the falling target (the pressure baseline's PID): a finger that pressed
    #: against its torque limit leads its servo's set-point by more than any force shows, which a
    #: fixed back-off speed would take seconds to unwind before the force fell
    gains: PIDGains = PIDGains()

    def __post_init__(self) -> None:
        check_positive("quiet_s", self.quiet_s)
        check_positive("quiet_evidence_s", self.quiet_evidence_s)
        check_positive("rate_counts_per_s", self.rate_counts_per_s)
        if not self.floor_pdc_counts > CONTACT_THRESHOLD_COUNTS:
            raise FingersMarlError(f"floor_pdc_counts={self.floor_pdc_counts!r} is not allowed; it must "
                                   f"exceed the contact threshold, {CONTACT_THRESHOLD_COUNTS} counts, "
                                   "or the finger could let go")


class LawFinger(TipSpeedFinger):
    """The law on one finger, on labels a subclass gives (:meth:`label`): l and the speed
    ``beta exp(alpha l)`` along the estimated normal. ``law`` is scaled to the sensor's frame rate."""

    def __init__(self, finger: FingerSpec, law: ControlLaw | None = None, *,
                 layout: ObservationLayout | None = None) -> None:
        law = law or ControlLaw()
        super().__init__(finger, damping_m=law.damping_m, contact_pdc_counts=law.contact_pdc_counts,
                         layout=layout)
        self.law = law.for_frame_rate(self.spec.frame_rate_hz)
        self.l_value = 0.0
        self.last_label = NO_CONTACT
        self.touched = False  # a label other than no contact came this episode
        #: the speed at l = _speed_l, kept while l stays (held without contact or at a bound): no exp
        self._speed_l, self._speed_mps = self.l_value, self.law.speed_mps(self.l_value)

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        self.l_value = 0.0
        self.last_label = NO_CONTACT
        self.touched = False
        self._speed_l, self._speed_mps = self.l_value, self.law.speed_mps(self.l_value)

    def label(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> int:
        """This frame's label (NO_CONTACT, CONTACT or SLIP)."""
        raise NotImplementedError

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        label = self.last_label = self.label(frame_counts, grounded_counts)
        if label != NO_CONTACT:
            self.touched = True
        elif self.touched and self.law.lost_contact_is_slip:
            label = SLIP  # the object left this finger: press back toward it
        self.l_value = self.law.update(self.l_value, label)
        if self.l_value != self._speed_l:
            self._speed_l, self._speed_mps = self.l_value, self.law.speed_mps(self.l_value)
        return self._speed_mps


class SlipPredictiveFinger(LawFinger):
    """One finger's controller (``slip``): its own observation (raw frame, own joint angles) in, its
    own joint velocities out, the paper's law on its own predictor's labels. ``layout`` is where
    those sit in the observation (by default the env's for this finger, ungrounded)."""

    def __init__(self, finger: FingerSpec, predictor: SlipPredictor, law: ControlLaw | None = None,
                 *, backend: str = "fast", layout: ObservationLayout | None = None) -> None:
        sensor = predictor.sensor
        if sensor != finger.tip.sensor:
            raise FingersMarlError(f"predictor for sensor {sensor!r} cannot drive finger {finger.name!r}, "
                                   f"which carries a {finger.tip.sensor!r}")
        super().__init__(finger, law, layout=layout)
        self.predictor = predictor
        self.backend = backend
        self._inference: FastSlipInference | None = None

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        super().start_episode(baseline_counts)
        self._inference = FastSlipInference(self.predictor, baseline_counts, backend=self.backend)

    def label(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> int:
        return self._inference.step(frame_counts)

    @property
    def backend_in_use(self) -> str | None:
        """The inference path ``backend`` resolved to this episode ("forest", "onnx", ...; None
        before the first episode): "fast" names a preference, not what runs."""
        return None if self._inference is None else self._inference.backend


class ReleaseFinger(SlipPredictiveFinger):
    """The law plus a release (``release``): once l has held no predicted slip for
    ``release.quiet_s`` (within ``release.quiet_evidence_s`` of its floor, contact predicted
    throughout), the finger backs off: a grounded-Pdc target falls from the pressure it had at
    ``release.rate_counts_per_s`` and a PID moves the tip along N to follow it, so the grip's
    margin returns toward the least that holds after a disturbance ends (the law alone can only
    press). Predicted slip that lifts l above that, or a lost contact, stops the release at once
    (and the law presses again). The target never falls below
    ``release.floor_pdc_counts``, and at that grounded Pdc the finger backs off no further: it never
    lets go."""

    def __init__(self, finger: FingerSpec, predictor: SlipPredictor, law: ControlLaw | None = None,
                 release: ReleaseParameters | None = None, *, backend: str = "fast",
                 layout: ObservationLayout | None = None) -> None:
        super().__init__(finger, predictor, law, backend=backend, layout=layout)
        self.release = release or ReleaseParameters()
        self.pid = PID(self.release.gains, self.frame_period_s)
        self.quiet_s = 0.0  # time since l last held predicted slip or the finger lost contact
        self.releasing = False
        self.target_pdc = 0.0  # the falling target while releasing (counts)
        #: l at or below this is quiet (ReleaseParameters.quiet_evidence_s)
        self.quiet_l = (self.law.l_min
                        + self.law.s_slip * self.law.frame_rate_hz * self.release.quiet_evidence_s)

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        super().start_episode(baseline_counts)
        self.quiet_s = 0.0
        self.releasing = False

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        press = super().tip_speed_mps(frame_counts, grounded_counts)
        quiet = self.last_label != NO_CONTACT and self.l_value <= self.quiet_l
        self.quiet_s = self.quiet_s + self.frame_period_s if quiet else 0.0
        r = self.release
        if self.quiet_s < r.quiet_s:
            self.releasing = False
            return press
        if not self.releasing:
            self.releasing = True
            self.target_pdc = self.grounded_pdc
            self.pid.reset()
        self.target_pdc = max(self.target_pdc - r.rate_counts_per_s * self.frame_period_s, r.floor_pdc_counts)
        speed = self.pid.step(self.target_pdc - self.grounded_pdc)
        return max(speed, 0.0) if self.grounded_pdc <= r.floor_pdc_counts else speed


class OracleFinger(LawFinger):
    """GROUND TRUTH: the law fed the simulator's true slip instead of a prediction (``oracle``), an
    upper bound for what a better predictor could give. Not a controller for a real hand: the
    bridge refuses it.

    Before each :meth:`act` the trial runner passes the step's true slip to :meth:`observe_truth`
    (the env's ``infos[agent]["slip"]``). The label is then the paper's automatic label with the
    truth for its motion: SLIP if the contact truly slid, else CONTACT if the finger's own grounded
    Pdc exceeds ``law.contact_pdc_counts`` (the label's contact rule), else NO_CONTACT.
    """

    uses_ground_truth = True

    def __init__(self, finger: FingerSpec, law: ControlLaw | None = None, *,
                 layout: ObservationLayout | None = None) -> None:
        super().__init__(finger, law, layout=layout)
        self._true_slip: bool | None = None

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        super().start_episode(baseline_counts)
        self._true_slip = None

    def observe_truth(self, slip: bool) -> None:
        """The simulator's true slip of this finger's contact at the frame :meth:`act` gets next."""
        if not isinstance(slip, bool | np.bool_):
            raise FingersMarlError(f"slip={slip!r} is not allowed; pass the env's infos[agent]['slip'] "
                                   "(True or False)")
        self._true_slip = bool(slip)

    def label(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> int:
        if self._true_slip is None:
            raise FingersMarlError("the oracle needs the step's true slip: call observe_truth(slip) "
                                   "before each act()")
        slip, self._true_slip = self._true_slip, None
        if self.grounded_pdc <= self.law.contact_pdc_counts:
            return NO_CONTACT
        return SLIP if slip else CONTACT
