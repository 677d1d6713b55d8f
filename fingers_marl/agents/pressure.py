"""The classical baseline (``pressure``): a PID per finger holding a constant grounded Pdc.

Each finger regulates its own grounded fluid pressure to a target: by default the pressure it had
when the episode started (the mean over its first ``start_window_s``), else a given number of
counts. The PID's output is a tip speed along the contact normal the finger estimates from its own
frame, as the law's (:class:`~fingers_marl.agents.tip_control.TipSpeedFinger`), so the two differ
only in what they regulate: a pressure, or predicted slip. The baseline knows nothing of slip; a
load that pulls the object along the pad leaves the pressure, and so the grip, where it was.

Gains, for the plant a press sees: grounded Pdc rises about 75 counts per newton at light contact
(``sensors.model``: 600 counts x (1 - exp(-F / 8 N)), slope 600 / 8 at F = 0) and a BioTac-like tip
takes 1e4 N/m (docs/sources.md section 5), so ``d Pdc / dt = G v`` with G about 7.5e5 counts per
metre of tip travel: an integrator. A proportional gain ``kp`` closes it with the time constant
``1 / (G kp)``: 1.33e-5 m/s per count gives 0.1 s (assumption: ten BioTac frames, slower than the
5 ms Pdc lag and Pdc's per-frame noise); the integral term, with ``integral_time_s`` four time
constants (a PI rule of thumb), takes out what a steady push into or away from the pad leaves.
No derivative term by default: Pdc's frame-to-frame noise (std up to 2 counts, section 2) would
drive it. The output is capped at the law's cap (2 mm/s), so both baselines move equally fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fingers_marl.agents.tip_control import TipSpeedFinger
from fingers_marl.constants import CONTACT_THRESHOLD_COUNTS
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.layout import ObservationLayout
from fingers_marl.spec.hands import FingerSpec

#: grounded Pdc per newton of normal force at light contact (sensors.model's defaults: rise 600
#: counts, force scale 8 N, slope 600 / 8) and the fingertip's contact stiffness (docs/sources.md
#: section 5): the plant gain the default gains are tuned for
PDC_COUNTS_PER_N = 75.0
TIP_STIFFNESS_N_PER_M = 1.0e4
#: the closed loop's time constant the default proportional gain gives (assumption: 10 BioTac frames)
LOOP_TIME_CONSTANT_S = 0.1


@dataclass(frozen=True)
class PIDGains:
    """A PID on an error in counts, its output a speed in m/s (derivative on the error)."""

    #: 1 / (G tau), G = PDC_COUNTS_PER_N x TIP_STIFFNESS_N_PER_M, tau = LOOP_TIME_CONSTANT_S
    kp_mps_per_count: float = 1.0 / (PDC_COUNTS_PER_N * TIP_STIFFNESS_N_PER_M * LOOP_TIME_CONSTANT_S)
    integral_time_s: float = 4.0 * LOOP_TIME_CONSTANT_S  # assumption: a PI rule of thumb
    derivative_time_s: float = 0.0  # none: Pdc's frame-to-frame noise would drive it
    #: the output's bound: the law's cap, exp(3) x 0.1 mm/s (agents.slip_control.ControlLaw)
    max_speed_mps: float = 1e-4 * float(np.exp(3.0))

    def __post_init__(self) -> None:
        check_positive("kp_mps_per_count", self.kp_mps_per_count)
        check_positive("integral_time_s", self.integral_time_s)
        check_positive("derivative_time_s", self.derivative_time_s, allow_zero=True)
        check_positive("max_speed_mps", self.max_speed_mps)


class PID:
    """A discrete PID with anti-windup, called once per frame of ``dt_s``.

    Anti-windup by conditional integration and clamping: the integral does not grow while the
    output is saturated in the error's direction, and its own share of the output never exceeds
    the bound, so a long saturation (a finger pressing against a stop) leaves no wound-up
    integral to overshoot with when the error turns.
    """

    def __init__(self, gains: PIDGains, dt_s: float) -> None:
        self.gains = gains
        self.dt_s = check_positive("dt_s", dt_s)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0  # the integral term's share of the output (m/s)
        self._previous: float | None = None

    def step(self, error: float) -> float:
        """The output for this frame's error (counts), within +-max_speed_mps."""
        g = self.gains
        limit = g.max_speed_mps
        derivative = 0.0 if self._previous is None else (error - self._previous) / self.dt_s
        self._previous = error
        p = g.kp_mps_per_count * error
        d = g.kp_mps_per_count * g.derivative_time_s * derivative
        grown = self.integral + g.kp_mps_per_count * error * self.dt_s / g.integral_time_s
        unclipped = p + grown + d
        if abs(unclipped) <= limit or np.sign(error) != np.sign(unclipped):
            self.integral = min(max(grown, -limit), limit)
        return min(max(p + self.integral + d, -limit), limit)


@dataclass(frozen=True)
class PressureParameters:
    """The pressure baseline's target and loop (assumptions unless a comment names a source)."""

    #: the grounded Pdc to hold (counts); None: the finger's own pressure at the episode's start
    target_pdc_counts: float | None = None
    #: the start pressure is the mean grounded Pdc over this long from the first frame (5 BioTac
    #: frames; averages Pdc's frame-to-frame noise, std up to 2 counts, docs/sources.md section 2)
    start_window_s: float = 0.05
    gains: PIDGains = PIDGains()
    damping_m: float = 0.01  # damped least squares from tip to joint velocities (as ControlLaw's)
    #: a grounded frame is a contact, for the normal estimate, above this Pdc (docs/sources.md 3)
    contact_pdc_counts: float = CONTACT_THRESHOLD_COUNTS

    def __post_init__(self) -> None:
        if self.target_pdc_counts is not None and not self.target_pdc_counts > self.contact_pdc_counts:
            raise FingersMarlError(f"target_pdc_counts={self.target_pdc_counts!r} is not allowed; it must "
                                   f"be None (the start pressure) or exceed the contact threshold, "
                                   f"{self.contact_pdc_counts} counts")
        check_positive("start_window_s", self.start_window_s)
        check_positive("damping_m", self.damping_m)


class PressureFinger(TipSpeedFinger):
    """One finger's PID on its own grounded Pdc (``pressure``): own observation in, own joint
    velocities out. Until the start window has passed (default target) the finger keeps still."""

    def __init__(self, finger: FingerSpec, params: PressureParameters | None = None, *,
                 layout: ObservationLayout | None = None) -> None:
        self.params = params or PressureParameters()
        super().__init__(finger, damping_m=self.params.damping_m,
                         contact_pdc_counts=self.params.contact_pdc_counts, layout=layout)
        self.pid = PID(self.params.gains, self.frame_period_s)
        self._window = max(1, int(round(self.params.start_window_s / self.frame_period_s)))
        self.target_pdc: float | None = None
        self._start: list[float] = []

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        self.pid.reset()
        self.target_pdc = self.params.target_pdc_counts
        self._start = []

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        if self.target_pdc is None:
            self._start.append(self.grounded_pdc)
            if len(self._start) < self._window:
                return 0.0
            self.target_pdc = float(np.mean(self._start))
        return self.pid.step(self.target_pdc - self.grounded_pdc)
