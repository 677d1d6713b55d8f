r"""BioTac / BioTac SP physics: per-fingertip contact state in, raw 12-bit counts out.

:class:`BioTacArray` simulates ``n_sensors`` sensors of one kind at once (one per fingertip,
vectorised across them). Call :meth:`BioTacArray.step` once per physics step (1 ms) with the
world's :class:`~fingers_marl.contact.ContactState`; it returns a frame array of shape
``(n_sensors, spec.frame_len)`` (dtype ``spec.dtype``) when the sensor delivers a frame (BioTac
every 10 ms, BioTac SP every 1 ms) and ``None`` otherwise. Frame layouts are in
:mod:`fingers_marl.spec.sensors`. Make a new array per episode: baselines are drawn at
construction.

Model (per sensor; F normal force [N], Ft tangential force [N], mu friction coefficient,
v sliding speed [m/s], u = clip(|Ft| / (mu F), 0, 1) friction utilisation; symbols in
parentheses are :class:`ModelParameters` fields, whose docs give each source):

Pdc (fluid pressure), counts::

    P*   = pdc_rise_max (1 - exp(-F / pdc_force_scale))           saturating rise
    P   <- P + (1 - exp(-dt / pdc_lag)) (P* - P)                  skin/fluid lag
    Pdc  = Pdc0 + P + pdc_per_tdc (W - W0) + noise                temperature drift

Pac (the same transducer, AC-coupled and 98.6x amplified: 36.5 Pa vs 0.37 Pa per count)::

    x    = P * pdc_pa_per_count / pac_pa_per_count                pressure in Pac counts
    h   <- a (h + x - x_prev),  a = tau / (tau + dt), tau = 1 / (2 pi pac_highpass)
           (make and break of contact swing Pac to the rails; a steady press decays to 0)
    g    = (F / force_ref)^force_exponent                          (0 off contact)
    A_sl = pac_slide_rms tex (v / slide_ref_speed)^slide_speed_exponent g     sliding texture
    w(u) = 6 [1 - (1-u)^(5/3) - (5u/6)(1 + (1-u)^(2/3))]         Mindlin's partial-slip
           dissipation, normalised to 1 at u = 1 (Johnson, Contact Mechanics 1985, sec. 7.3):
           ~u^3 at small load, steep as u -> 1: the rim of the patch micro-slips first
    A_pr = precursor_rms w(u) r g [not sliding]                   partial-slip precursor,
    r    = min(|du/dt| / precursor_ref_rate, 1)                   ...only while the load changes:
           the slip annulus grows (or recedes) only as the tangential load changes, a constant
           load dissipates nothing (Johnson 1985, sec. 7.3), so a still press stays quiet
    B   <- B exp(-dt / burst_decay) + stick_slip_burst [event] + slip_onset_burst [onset]
           event: sliding, v < stick_slip_max_speed, with probability
           stick_slip_rate ss dt per step; onset: the contact starts to slide after it
           stuck for at least onset_min_stick (a let-go needs a re-formed stick zone; the
           solver's 1..3 ms re-sticks while sliding are chatter, not new onsets)
    Pac  = Pac0 + h + sqrt(s_rest^2 + A_sl^2 + A_pr^2 + B^2) z,   z unit AR(1) noise at the Pac
           rate with lag-1 correlation pac_lag1_correlation (measured on the real recording)

Electrodes (impedance to the skin's ground; docs/sources.md: Z = (4095/E - 1) 10 kOhm)::

    c    = location + Ft/|Ft| min(shear_compliance mu F (1 - (1-u)^(2/3)), shear_shift_max)
           contact centre dragged by shear: Mindlin's tangential displacement grows as the
           stick zone shrinks, so the pattern moves before gross slip
    k_i  = exp(-(|e_i - c|^2 - skin_thickness^2) / (2 electrode_spread^2))   ~1 over an electrode
    Z_i  = Z0_i exp(F k_i / electrode_force_scale)               fluid gap over e_i closes
    E_i  = 4095 / (1 + Z_i / 10 kOhm) + noise,  Z0_i from the drawn rest count E0_i

Temperature (heated skin losing heat to a cooler object)::

    phi  = e_obj / (e_obj + e_skin)                               contact temperature weight
    C*   = skin_above_ambient phi (1 - exp(-F / contact_area_force))
    C   <- C + (1 - exp(-dt / thermal_lag)) (C* - C)              interface cooling [K]
    W   <- W + (1 - exp(-dt / tdc_warmup_tau)) (tdc_warmup - W)   warm-up after power-on
    Tdc  = Tdc0 + W - tdc_counts_per_k C + noise
    Tac  = Tac0 + tac_counts_per_k HP(C; tac_highpass_tau) + noise     (rises on cooling)

Counts are rounded, clipped to 0..4095 (saturation) and stored as ``spec.dtype``. Rest values
(Pdc0, Pac0, E0_i, Tdc0, Tac0), rest noise levels (electrode noise scattered per electrode around
a per-sensor median) and the time since power-on are drawn per sensor from the real ranges
(:data:`fingers_marl.spec.sensors.REST_STATISTICS`). Channels are sampled at their own rates
(``spec.*_rate_hz``; Pdc and the electrodes tick with the frame on both devices, Tdc/Tac at 100
or 200 Hz) and hold their last sample in between; the internal states update every physics
step. Rest noise is white except Pac's, whose successive samples are correlated as measured.
Every random draw comes from the generator given at
construction (faults from a child spawned from it, so switching a fault on does not change the
sensor noise). A still press (constant F, no sliding, u small) gives rest noise only on Pac
once the 10 Hz high-pass transient has decayed (about 50 ms).

Faults (switches): :meth:`~BioTacArray.set_dropped_frames`, :meth:`~BioTacArray.stick_channel`,
:meth:`~BioTacArray.noise_burst`, :meth:`~BioTacArray.set_silent`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from scipy.signal import lfilter

from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.sensors.materials import SKIN_THERMAL_EFFUSIVITY, Material, resolve_materials
from fingers_marl.spec.sensors import (
    COUNT_MAX,
    COUNT_MIN,
    SENSOR_SPECS,
    SensorSpec,
    electrode_rest_pattern,
    get_sensor_spec,
)

_US_PER_S = 1_000_000


@dataclass(frozen=True)
class ModelParameters:
    """Every constant of the model, with its source. Override any by ``dataclasses.replace``."""

    # --- transducer (docs/sources.md section 2, SynTouch manual) ---
    pdc_pa_per_count: float = 36.5  # docs/sources.md: Pdc 0.0365 kPa per count
    pac_pa_per_count: float = 0.37  # docs/sources.md: Pac 0.37 Pa per count
    pac_highpass_hz: float = 10.0  # docs/sources.md: Pac band 10..1040 Hz
    electrode_divider_ohm: float = 10e3  # docs/sources.md: Z = (4095/E - 1) * 10 kOhm
    # --- Pdc against force ---
    # assumption: 600 counts at saturation and 8 N scale give +71 counts at 1 N and +317 at a firm
    # 6 N press, inside the recorded 150..480 count press rises (docs/sources.md); the paper's targets
    # 20/50/80 counts are then 0.3/0.7/1.2 N, and contact detection at 8..10 counts is ~0.12 N.
    pdc_rise_max_counts: float = 600.0
    pdc_force_scale_n: float = 8.0
    pdc_lag_s: float = 0.005  # assumption: skin and fluid settle within a few ms
    pdc_per_tdc_count: float = 0.1  # assumption: docs/sources.md "it drifts with temperature"
    # --- Pac vibration ---
    # calibrated: docs/sources.md per-frame RMS while sliding over 20 materials, median ~110 counts; we
    # put that at the reference texture, 20 mm/s and 1 N (assumed typical exploration values)
    pac_slide_rms_counts: float = 110.0
    slide_ref_speed_mps: float = 0.02
    slide_speed_exponent: float = 0.5  # assumption: vibration grows sub-linearly with speed
    force_ref_n: float = 1.0
    force_exponent: float = 0.5  # assumption: vibration amplitude ~ sqrt(normal force)
    #: assumption: partial-slip micro-vibration at u -> 1, about a quarter of the sliding texture
    #: vibration at the reference (110): the slip annulus is a thin rim of the patch, whose micro-slips
    #: are small against gross sliding of the whole patch (the first cut's 60 made a loaded stick
    #: almost as loud as a slow slide on a smooth object)
    precursor_rms_counts: float = 30.0
    #: assumption: a load that takes the contact from rest to its friction limit within 2 s or
    #: faster makes the full precursor; slower loading proportionally less, a constant load none
    precursor_ref_rate_per_s: float = 0.5
    stick_slip_max_speed_mps: float = 0.005  # assumption: stick-slip only at slow sliding
    stick_slip_rate_hz: float = 30.0  # assumption: tens of Hz for silicone on smooth surfaces
    stick_slip_burst_counts: float = 300.0  # assumption
    slip_onset_burst_counts: float = 400.0  # assumption: a burst when the whole contact lets go
    #: assumption: ...after it held for at least 20 ms. A fingertip's stick zone re-forms over the
    #: patch only as the skin relaxes tangentially (tens of ms); PyBullet's contacts re-stick for
    #: 1..3 ms at a time while sliding (solver chatter, measured in the collection survey: 66..93 %
    #: of slip starts came after under 5 ms of stick), and each made a full 400-count burst
    onset_min_stick_s: float = 0.020
    burst_decay_s: float = 0.005  # assumption: the skin rings for a few ms
    burst_floor_counts: float = 0.01  # a decayed burst below this is dropped (far below rest noise)
    # --- electrodes ---
    skin_thickness_m: float = 2.5e-3  # assumption: 7.5 mm skin surface over a ~5 mm core (Lin 2013)
    electrode_spread_m: float = 3.0e-3  # assumption: about the electrode spacing (3.5 mm)
    # assumption: a firm 6 N press right over an electrode closes its gap to exp(-1.5): a drop of
    # about 1000..1700 counts from 2500..3300 (docs/sources.md: to 500..2000 in recorded presses)
    electrode_force_scale_n: float = 4.0
    shear_compliance_m_per_n: float = 1.0e-3  # assumption: ~1 N/mm tangential skin stiffness, as a
    # human fingertip's; Mindlin's (1-(1-u)^(2/3)) makes the initial stiffness 1.5x that
    shear_shift_max_m: float = 2.5e-3  # assumption: the skin cannot slide further over the core
    # --- temperature ---
    skin_above_ambient_k: float = 10.0  # assumption: the heater keeps the skin ~10 K above room
    contact_area_force_n: float = 1.0  # assumption: the heat-exchanging area saturates above ~1 N
    thermal_lag_s: float = 0.2  # assumption: skin and thermistor lag
    tac_highpass_s: float = 2.0  # assumption: Tac is Tdc AC-coupled
    #: calibrated: a steel contact moves Tac ~700 counts (docs/sources.md section 2: 500..1000)
    tac_counts_per_k: float = 90.0
    tdc_counts_per_k: float = 25.0  # assumption
    tdc_warmup_counts: float = 200.0  # docs/sources.md: Tdc warms by about 200 counts over the first hour
    tdc_warmup_tau_s: float = 1200.0  # assumption: "over the first hour" = 3 time constants
    max_time_since_power_on_s: float = 3600.0  # assumption: each sensor starts 0..1 h after power-on
    # --- sim-to-real options (defaults: the simulator as it was) ---
    #: "independent": each electrode's rest level drawn on its own from the real range;
    #: "shared_pattern": a sensor's mean level plus the pattern real sensors share
    #: (``spec.sensors.electrode_rest_pattern``, measured on the shipped recording; BioTac SP only)
    electrode_rest: str = "independent"
    #: the electrodes' noise scaled by this (1: the rest recording's 100 Hz noise; a real
    #: recording in steady contact can be quieter, docs/sources.md section 2)
    electrode_noise_scale: float = 1.0
    # --- implementation ---
    noise_block_steps: int = 256  # random draws are made in blocks of this many steps
    tiny_force_n: float = 1e-12  # guards divisions by a zero force
    electrode_force_ratio_cap: float = 400.0  # guards exp() overflow; the electrode reads 0 long before


DEFAULT_PARAMETERS = ModelParameters()
#: the ways electrode rest levels are drawn (``ModelParameters.electrode_rest``)
ELECTRODE_REST_MODELS: tuple[str, ...] = ("independent", "shared_pattern")


def _shared_pattern_levels(spec: SensorSpec, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, n_electrodes) rest levels: each sensor's mean plus the shared pattern plus a residual."""
    shared = electrode_rest_pattern()
    if shared.pattern_counts.shape != (spec.n_electrodes,):
        raise FingersMarlError(
            f"electrode_rest='shared_pattern' needs the BioTac SP's {shared.pattern_counts.size} electrodes; "
            f"sensor {spec.name!r} has {spec.n_electrodes} (no recording of it ships): use 'independent'"
        )
    mean = shared.mean_counts.draw(rng, (n, 1))
    residual = rng.normal(0.0, shared.residual_std_counts, (n, spec.n_electrodes))
    return np.clip(mean + shared.pattern_counts[None, :] + residual, COUNT_MIN, COUNT_MAX)


@dataclass
class _Faults:
    """Fault switches, one entry per sensor."""

    drop_probability: np.ndarray
    burst_std: np.ndarray
    burst_until_us: np.ndarray
    silent: np.ndarray
    stuck: dict = field(default_factory=dict)  # (sensor, channel) -> held count, None until set

    @property
    def any(self) -> bool:
        return bool(self.stuck) or bool(self.silent.any() or self.drop_probability.any()
                                        or self.burst_std.any())


class BioTacArray:
    """``n_sensors`` simulated BioTacs (or SPs) of one kind, each with its own baselines and noise.

    Args:
        spec: a :class:`SensorSpec` or its name ("biotac", "biotac_sp").
        n_sensors: how many fingertips (rows of every ContactState given to :meth:`step`).
        rng: the only source of randomness (baselines, noise, faults).
        material: what the sensors touch: a name of ``MATERIALS``, a Material, or one per sensor.
        params: model constants (:class:`ModelParameters`).
    """

    def __init__(self, spec: SensorSpec | str, n_sensors: int, rng: np.random.Generator,
                 material: str | Material | Sequence[str | Material] = "box",
                 params: ModelParameters = DEFAULT_PARAMETERS) -> None:
        if isinstance(spec, str):
            spec = get_sensor_spec(spec)
        elif not isinstance(spec, SensorSpec):
            check_choice("spec", spec, SENSOR_SPECS)
        if not isinstance(n_sensors, int | np.integer) or isinstance(n_sensors, bool) or n_sensors < 1:
            raise FingersMarlError(f"n_sensors={n_sensors!r} is not allowed; it must be an integer >= 1")
        if not isinstance(rng, np.random.Generator):
            raise FingersMarlError(f"rng={rng!r} is not allowed; pass a numpy.random.Generator")
        self.spec, self.n_sensors, self.params = spec, int(n_sensors), params
        self._rng = rng
        self._fault_rng = rng.spawn(1)[0]
        sl = spec.channel_slices
        self._i_pdc, self._i_tdc, self._i_tac = sl["pdc"].start, sl["tdc"].start, sl["tac"].start
        self._sl_pac, self._sl_el = sl["pac"], sl["electrodes"]
        pac_std, warm0 = self._draw_rest(rng)
        self._precompute(pac_std, warm0)
        self._k = self._constants()
        self._init_state(warm0)
        self._coeff_cache: dict[int, tuple] = {}
        self._v = self._views()
        self.set_material(material)
        self.clear_faults()

    def _draw_rest(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Per-instance rest values (``_base``) and noise levels (``_std``), drawn from the real
        ranges; returns Pac's rest noise and the Tdc warm-up at construction, per sensor."""
        n, spec, sl, p = self.n_sensors, self.spec, self.spec.channel_slices, self.params
        n_e = spec.n_electrodes
        rest = spec.rest
        base = np.empty((n, spec.frame_len))
        base[:, sl["pdc"]] = rest.pdc_counts.draw(rng, (n, 1))
        base[:, sl["pac"]] = rest.pac_counts.draw(rng, (n, 1))
        check_choice("electrode_rest", p.electrode_rest, ELECTRODE_REST_MODELS)
        if p.electrode_rest == "shared_pattern":
            base[:, sl["electrodes"]] = _shared_pattern_levels(spec, rng, n)
        else:
            base[:, sl["electrodes"]] = rest.electrode_counts.draw(rng, (n, n_e))
        base[:, sl["tdc"]] = rest.tdc_counts.draw(rng, (n, 1))
        base[:, sl["tac"]] = rest.tac_counts.draw(rng, (n, 1))
        self._base = base
        pac_std = rest.pac_noise_std.draw(rng, n)
        el_median = rest.electrode_noise_median_std.draw(rng, (n, 1))
        # electrodes of one sensor scatter around its median (the real ones span about x1.7)
        spread = np.log(rest.electrode_noise_median_std.high / rest.electrode_noise_median_std.low)
        el_std = np.minimum(el_median * np.exp(rng.uniform(-0.5, 0.5, (n, n_e)) * spread),
                            rest.electrode_noise_max_std)
        if p.electrode_noise_scale != 1.0:
            el_std = el_std * p.electrode_noise_scale
        # noise block columns: the frame's own layout (Pdc, electrodes; 0 on Pac, Tdc, Tac), then
        # Tdc and Tac, which are sampled more slowly and hold their noisy sample
        if spec.pdc_rate_hz != spec.frame_rate_hz or spec.electrode_rate_hz != spec.frame_rate_hz:
            raise FingersMarlError(
                f"spec {spec.name!r}: Pdc and electrodes must be sampled at the frame rate")
        std = np.zeros((n, spec.frame_len + 2))
        std[:, self._i_pdc] = rest.pdc_noise_std.draw(rng, n, log=True)
        std[:, -2] = rest.tdc_noise_std.draw(rng, n)
        std[:, -1] = rest.tac_noise_std.draw(rng, n)
        std[:, sl["electrodes"]] = el_std
        self._std = std
        self._noise_offset = np.zeros((n, spec.frame_len + 2))  # added to every noise row
        self._noise_offset[:, sl["pac"]] = base[:, sl["pac"]]  # Pac is kept zero-mean inside
        age_s = rng.uniform(0.0, p.max_time_since_power_on_s, n)
        warm0 = p.tdc_warmup_counts * -np.expm1(-age_s / p.tdc_warmup_tau_s)
        return pac_std, warm0

    def _precompute(self, pac_std: np.ndarray, warm0: np.ndarray) -> None:
        """Per-sensor offsets of the sampled channels and the electrode kernel."""
        n, spec, sl, p = self.n_sensors, self.spec, self.spec.channel_slices, self.params
        n_e = spec.n_electrodes
        base = self._base
        self._pdc_offset = base[:, self._i_pdc] - p.pdc_per_tdc_count * warm0
        self._pdc_now = base[:, self._i_pdc].copy()  # offset plus drift, updated at the Tdc rate
        self._tdc_base = base[:, self._i_tdc] - warm0  # so that Tdc starts at its drawn rest value
        self._tac_base = base[:, self._i_tac].copy()
        self._pac_rest_std = pac_std
        self._log_z0 = np.log(COUNT_MAX / base[:, sl["electrodes"]] - 1.0)  # ln(Z0 / divider)
        # electrode kernel: |e - c|^2 - t^2 = (|e|^2 - t^2) + c.(-2 e) + |c|^2
        e_pos = np.asarray(spec.electrode_positions_m, dtype=float)
        neg_inv_2s2 = -1.0 / (2.0 * p.electrode_spread_m**2)
        kernel = np.vstack([-2.0 * e_pos.T, np.ones(n_e), (e_pos**2).sum(axis=1) - p.skin_thickness_m**2])
        self._e_kernel = np.vstack([kernel * neg_inv_2s2, np.ones(n_e)])
        self._center_aug = np.ones((n, 6))
        self._contact_shapes = ((n, 3), (n, 3), (n, 3), (n,), (n,), (n,))
        self._el_one = np.ones((n, n_e))
        self._el_full_scale = np.full((n, n_e), float(COUNT_MAX))

    def _constants(self) -> SimpleNamespace:
        """The hot path's constant operands, each of the shape it is used at."""
        n, p = self.n_sensors, self.params
        full = lambda v: np.full(n, float(v))  # noqa: E731 - same-shape operands for the hot path
        return SimpleNamespace(
            one=full(1.0), tiny=full(p.tiny_force_n), tiny2=np.full((2, n), p.tiny_force_n), ones3=np.ones(3),
            vibration_exponents=np.repeat([[p.slide_speed_exponent], [p.force_exponent]], n, axis=1),
            a_pre=full(p.precursor_rms_counts), stick_slip_speed=full(p.stick_slip_max_speed_mps),
            stick_slip_burst=full(p.stick_slip_burst_counts), onset_burst=full(p.slip_onset_burst_counts),
            # lockstep operands, rows (precursor, shift): * (-A, -1), + (5A, 1), + (-5A, -0.0); then caps
            # (shear_shift_max, 1, electrode_force_ratio_cap) on (shift, r, F / electrode_force_scale)
            lock_mul=np.repeat([[-p.precursor_rms_counts], [-1.0]], n, axis=1),
            lock_add=np.repeat([[5.0 * p.precursor_rms_counts], [1.0]], n, axis=1),
            lock_sub=np.repeat([[-5.0 * p.precursor_rms_counts], [-0.0]], n, axis=1),
            caps=np.repeat([[p.shear_shift_max_m], [1.0], [p.electrode_force_ratio_cap]], n, axis=1),
            ff_scales=np.repeat([[1.0 / p.slide_ref_speed_mps], [1.0 / p.force_ref_n],
                                 [-1.0 / p.pdc_force_scale_n], [-1.0 / p.contact_area_force_n],
                                 [1.0 / p.electrode_force_scale_n]], n, axis=1),
            hp_in_scale=np.repeat([[p.pdc_pa_per_count / p.pac_pa_per_count], [1.0]], n, axis=1),
        )

    def _init_state(self, warm0: np.ndarray) -> None:
        """The dynamic state (rows of one array so each update is one numpy call), the Pac history
        and the noise blocks, all empty or at rest."""
        n, spec, sl, p = self.n_sensors, self.spec, self.spec.channel_slices, self.params
        base = self._base
        # lag rows: 0 Pdc rise from force (counts), 1 interface cooling (K), 2 Tdc warm-up (counts)
        self._lag = np.stack([np.zeros(n), np.zeros(n), warm0])
        self._lag_target = np.empty((3, n))
        self._lag_target[2] = p.tdc_warmup_counts
        self._lag_step = np.empty((3, n))  # scratch: the target rows must survive the update
        # high-pass rows: 0 Pac (Pac counts), 1 Tac (K); inputs = lag[:2] * _hp_in_scale
        self._hp = np.zeros((2, n))
        self._hp_prev = np.zeros((2, n))
        self._burst = np.zeros(n)
        self._onset_min_stick_us = round(p.onset_min_stick_s * _US_PER_S)
        self._burst_live = False  # any burst above burst_floor_counts (else the burst math is skipped)
        self._last_slip_us = np.full(n, -(2**62), dtype=np.int64)  # time of the last sliding step
        self._slip_list = [False] * n  # which contacts slid in the previous step
        self._prev_u = np.zeros(n)
        self._frame_f = base.copy()  # float frame: channels hold their last sample (noise-free
        self._frame_f[:, sl["pac"]] = 0.0  # except Tdc/Tac; Pac zero-mean): noise rows go on top
        self._max_new = self._pac_samples_between(0, spec.frame_period_us) + 1
        # zero-mean Pac samples, time-major (sample, sensor): the per-step writes are contiguous
        self._pac_hist = np.zeros((spec.pac_slots + self._max_new, n))
        self._pac_w = spec.pac_slots  # write position in _pac_hist
        self._pac_new_count = 0
        self._pac_new_count_out = 0
        self._latest: np.ndarray | None = None
        self._last = np.zeros((n, spec.frame_len), dtype=spec.dtype)  # last delivered, per sensor
        self._all_delivered = np.ones(n, dtype=bool)
        self._delivered = np.zeros(n, dtype=bool)
        # noise, drawn in blocks (fixed order: Gaussian block, uniform block, Pac stream)
        self._rho = spec.rest.pac_lag1_correlation
        self._ar_zi = np.zeros((1, n))
        self._pac_stream = np.empty((0, n))  # unit AR(1) noise, time-major
        self._pac_ptr = 0
        self._gauss = np.empty((0, n, spec.frame_len))
        self._gauss_temp = np.empty((0, 2, n))
        self._qbuf = np.empty((n, spec.frame_len))
        self._dtype = spec.dtype
        self._count_max = np.full((n, spec.frame_len), float(COUNT_MAX))
        self._count_min = np.full((n, spec.frame_len), float(COUNT_MIN))
        self._unif = np.empty((0, n))
        self._block_ptr = 0

    def _views(self) -> SimpleNamespace:
        """Scratch buffers of the hot path and fixed views into them and into the state arrays.

        On 5 sensors making a view costs about half of the arithmetic on it, so :meth:`step`
        slices nothing; rows that take the same operation are adjacent, so that one call does them.
        """
        n, sl, slots = self.n_sensors, self.spec.channel_slices, self.spec.pac_slots
        vec = np.empty((3 * n, 3))  # rows: tangential forces, sliding velocities, locations
        squares = np.empty((3, n))  # |Ft|^2, speed^2, |location|^2: one matrix product
        rows = np.empty((8, n))  # q = (1-u)^(1/3), mu F, |Ft|, speed, F four times
        # lockstep rows (see step): precursor A w(u), shear shift, load rate r, F / electrode_force_scale
        lock = np.empty((4, n))
        q2_shear = np.empty((2, n))  # q^2, shear_compliance
        q2_shear[1] = self.params.shear_compliance_m_per_n
        # ff rows (speed, F, F, F, F) times ff_scales: speed / slide_ref_speed, F / force_ref,
        # -F / pdc_force_scale, -F / contact_area_force, F / electrode_force_scale
        ff = np.empty((5, n))
        floors = np.empty((2, n))  # max(mu F, tiny), max(|Ft|, tiny)
        frame, lag, aug = self._frame_f, self._lag, self._center_aug
        vibration = np.empty((2, n))  # rows: slide, g (see step)
        pac_tile = np.empty((self._max_new, n))
        return SimpleNamespace(
            vec=vec, ft=vec[:n], velocity=vec[n:2 * n], location=vec[2 * n:],
            squares=squares.reshape(-1), squares_ft_speed=squares[:2].reshape(-1),
            q=rows[0], q_limit=rows[:2], limit=rows[1], limit_ft=rows[1:3], ft_speed=rows[2:4].reshape(-1),
            ft_mag=rows[2], speed=rows[3], force4=rows[4:], speed_force=rows[3:], floors=floors,
            limit_floor=floors[0], ft_floor=floors[1], q2=q2_shear[0], q2_shear=q2_shear,
            lock=lock[:2], pre=lock[0], shift=lock[1], rate=lock[2], force_term=lock[3], capped=lock[1:],
            ff=ff, ff_vibration=ff[:2], ff_exp=ff[2:4], ff_electrode=ff[4],
            lag_pdc=lag[0], lag_cooling=lag[1], lag_warm=lag[2], lag_hp_in=lag[:2],
            target_force=self._lag_target[:2], hp_pac=self._hp[0], hp_tac=self._hp[1],
            frame_pdc=frame[:, self._i_pdc], frame_tdc=frame[:, self._i_tdc], frame_tac=frame[:, self._i_tac],
            frame_pac=frame[:, sl["pac"]], frame_electrodes=frame[:, sl["electrodes"]],
            pac_kept=self._pac_hist[:slots], frame_pac_t=frame[:, sl["pac"]].T,
            pac_newest_t={w: self._pac_hist[w - slots:w].T for w in range(slots, len(self._pac_hist) + 1)},
            pac_tiles=[pac_tile[:m] for m in range(len(pac_tile) + 1)],  # m rows for m new samples
            vibration=vibration, slide=vibration[0], g=vibration[1],
            shift_col=lock[1][:, None], shift3=np.empty((n, 3)), centre=np.empty((n, 3)),
            aug_center=aug[:, :3], aug_center_sq=aug[:, 3], aug_log_force=aug[:, 5],
            el_arg=np.empty((n, self.spec.n_electrodes)),
        )

    def __getstate__(self) -> dict:
        """Copies and pickles rebuild the views of the hot path (a copied view would no longer
        share memory with the copied state)."""
        state = self.__dict__.copy()
        del state["_v"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._v = self._views()

    # ------------------------------------------------------------------ public state
    @property
    def time_s(self) -> float:
        """Simulated time since construction."""
        return self._t_us / _US_PER_S

    @property
    def rest_counts(self) -> np.ndarray:
        """This instance's drawn rest value of every frame index, shape (n_sensors, frame_len)."""
        return self._base.copy()

    @property
    def delivered(self) -> np.ndarray:
        """Which sensors delivered the latest frame (False: dropped or silent), shape (n_sensors,)."""
        return self._delivered.copy() if self._latest is not None else np.zeros(self.n_sensors, bool)

    @property
    def pac_new_count(self) -> int:
        """How many of the latest frame's Pac slots are new samples (the rest repeat older ones)."""
        return self._pac_new_count_out

    @property
    def latest_frame(self) -> np.ndarray | None:
        """The latest frame returned by :meth:`step` (a copy), or None before the first."""
        return None if self._latest is None else self._latest.copy()

    def set_material(self, material: str | Material | Sequence[str | Material]) -> None:
        """What each sensor touches from now on (one name/Material, or one per sensor)."""
        mats = resolve_materials(material, self.n_sensors)
        p = self.params
        self.materials = tuple(mats)
        self._slide_gain = p.pac_slide_rms_counts * np.array([m.texture_gain for m in mats])
        self._ss_gain = np.array([m.stick_slip_gain for m in mats])
        e = np.array([m.thermal_effusivity for m in mats])
        phi = e / (e + SKIN_THERMAL_EFFUSIVITY)
        self._target_scale = np.stack([np.full(self.n_sensors, -p.pdc_rise_max_counts),
                                       -p.skin_above_ambient_k * phi])
        self._coeff_cache = {}

    # ------------------------------------------------------------------ faults
    def clear_faults(self) -> None:
        """Switch every fault off."""
        n = self.n_sensors
        self._faults = _Faults(drop_probability=np.zeros(n), burst_std=np.zeros(n),
                               burst_until_us=np.zeros(n, dtype=np.int64), silent=np.zeros(n, dtype=bool))
        self._faulty = False

    def set_dropped_frames(self, probability: float, sensors: Sequence[int] | None = None) -> None:
        """Each frame of ``sensors`` (default all) is lost with ``probability``.

        A lost frame repeats that sensor's last delivered frame and its :attr:`delivered` is False.
        """
        if not 0.0 <= probability <= 1.0:
            raise FingersMarlError(f"probability={probability!r} is not allowed; it must be in [0, 1]")
        self._faults.drop_probability[self._sensor_index(sensors)] = probability
        self._switch_faults()

    def stick_channel(self, sensor: int, channel: int | str) -> None:
        """Frame index ``channel`` (an int or a name of ``spec.channel_names``) of ``sensor`` holds
        the value of the next frame for ever (a stuck ADC channel)."""
        s = int(self._sensor_index([sensor])[0])
        if isinstance(channel, str):
            check_choice("channel", channel, self.spec.channel_names)
            channel = self.spec.channel_names.index(channel)
        if not 0 <= int(channel) < self.spec.frame_len:
            raise FingersMarlError(
                f"channel={channel!r} is not allowed; it must be in 0..{self.spec.frame_len - 1}")
        self._faults.stuck[(s, int(channel))] = None
        self._switch_faults()

    def noise_burst(self, sensor: int, std_counts: float, duration_s: float) -> None:
        """Add white noise of ``std_counts`` to every channel of ``sensor`` for ``duration_s``."""
        s = self._sensor_index([sensor])
        if not (std_counts >= 0 and duration_s >= 0):
            raise FingersMarlError(f"std_counts={std_counts!r}, duration_s={duration_s!r} are not allowed; "
                                   "both must be finite and >= 0")
        self._faults.burst_std[s] = std_counts
        self._faults.burst_until_us[s] = self._t_us + round(duration_s * _US_PER_S)
        self._switch_faults()

    def set_silent(self, sensor: int, silent: bool = True) -> None:
        """A silent sensor reads 0 on every channel (as the unplugged sensors of the real recording
        do on Pac, Tdc and the electrodes) and is not :attr:`delivered`."""
        self._faults.silent[self._sensor_index([sensor])] = bool(silent)
        self._switch_faults()

    def _switch_faults(self) -> None:
        """Faults on: track the last delivered frame per sensor from the latest frame on."""
        if not self._faulty and self._latest is not None:
            self._last[self._delivered] = self._latest[self._delivered]
        self._faulty = self._faults.any

    def _sensor_index(self, sensors) -> np.ndarray:
        if sensors is None:
            return np.arange(self.n_sensors)
        idx = np.asarray(list(sensors))
        if idx.size == 0 or idx.dtype.kind not in "iu" or idx.min() < 0 or idx.max() >= self.n_sensors:
            raise FingersMarlError(
                f"sensors={list(sensors)!r} is not allowed; give indices in 0..{self.n_sensors - 1}")
        return idx

    # ------------------------------------------------------------------ stepping
    _t_us = 0

    def _pac_samples_between(self, t0_us: int, t1_us: int) -> int:
        r = self.spec.pac_rate_hz
        return t1_us * r // _US_PER_S - t0_us * r // _US_PER_S

    def _coeffs(self, dt_s: float) -> tuple:
        """Filter coefficients for one step of ``dt_s``, cached per step length (the step looks them up)."""
        period = self.spec.frame_period_us
        ok = isinstance(dt_s, float | int) and dt_s == dt_s and 0 < dt_s * _US_PER_S <= period
        dt_us = round(dt_s * _US_PER_S) if ok else 0
        if not (ok and dt_us >= 1 and abs(dt_us - dt_s * _US_PER_S) < 1e-6):
            raise FingersMarlError(
                f"dt_s={dt_s!r} is not allowed; it must be a whole number of microseconds in "
                f"(0, {period / _US_PER_S}] (one frame period)")
        p, dt = self.params, dt_us / _US_PER_S
        tau_pac = 1.0 / (2.0 * np.pi * p.pac_highpass_hz)
        n = self.n_sensors
        coeffs = (
            dt_us,
            np.repeat([[-np.expm1(-dt / p.pdc_lag_s)], [-np.expm1(-dt / p.thermal_lag_s)],
                       [-np.expm1(-dt / p.tdc_warmup_tau_s)]], n, axis=1),
            np.repeat([[tau_pac / (tau_pac + dt)], [p.tac_highpass_s / (p.tac_highpass_s + dt)]], n, axis=1),
            np.full(n, np.exp(-dt / p.burst_decay_s)),
            p.stick_slip_rate_hz * dt * self._ss_gain,
            np.full(n, 1.0 / (dt_s * p.precursor_ref_rate_per_s)),  # |du/dt| / precursor_ref_rate per |du|
        )
        self._coeff_cache[dt_s] = coeffs
        return coeffs

    def _check_contact(self, contact: ContactState) -> None:
        """Shapes and signs (cheap); finiteness is checked on derived sums in :meth:`step`."""
        if not isinstance(contact, ContactState):
            raise FingersMarlError(f"contact={type(contact).__name__} is not allowed; pass a ContactState")
        n = self.n_sensors
        f = contact.normal_force_n
        if f.shape != (n,):
            raise FingersMarlError(
                f"contact has {f.shape[0] if f.ndim else 0} tips (normal_force_n shape {f.shape}); "
                f"this BioTacArray has n_sensors={n}")
        fl = f.tolist()  # a Python list of 5 floats is quicker to check than a numpy reduction
        if not (min(fl) >= 0.0 and math.isfinite(sum(fl))):
            raise FingersMarlError(
                f"contact.normal_force_n={f.tolist()!r} is not allowed; it must be finite and >= 0")
        if (contact.tangential_force_tip_n.shape, contact.sliding_velocity_tip_mps.shape,
                contact.location_tip_m.shape, contact.friction_coefficient.shape, contact.in_contact.shape,
                contact.slip.shape) != self._contact_shapes:
            raise FingersMarlError(f"contact arrays must have {n} rows (one per tip): (n,) or (n, 3)")

    def _not_finite(self, contact: ContactState) -> FingersMarlError:
        bad = [k for k in ("normal_force_n", "tangential_force_tip_n", "location_tip_m",
                           "sliding_velocity_tip_mps", "friction_coefficient")
               if not np.isfinite(getattr(contact, k)).all()]
        return FingersMarlError(f"contact.{', '.join(bad)} holds NaN or inf; every value must be finite")

    def _refill(self, m_needed: int) -> None:
        """Draw the next block of noise (all from the generator, in a fixed order)."""
        n, b = self.n_sensors, self.params.noise_block_steps
        if self._block_ptr >= self._gauss.shape[0]:
            gauss = self._rng.standard_normal((b, n, self._std.shape[1])) * self._std
            gauss += self._noise_offset
            self._gauss = np.ascontiguousarray(gauss[..., :-2])  # frame-shaped rows
            self._gauss_temp = np.ascontiguousarray(gauss[..., -2:].swapaxes(1, 2))  # rows Tdc, Tac
            self._unif = self._rng.random((b, n))
            self._block_ptr = 0
        if self._pac_ptr + m_needed > self._pac_stream.shape[0]:
            left = self._pac_stream[self._pac_ptr:]
            w = self._rng.standard_normal((n, b * self._max_new)) * np.sqrt(1.0 - self._rho**2)
            ar, self._ar_zi = lfilter([1.0], [1.0, -self._rho], w.T, axis=0, zi=self._ar_zi)
            self._pac_stream = np.concatenate([left, ar], axis=0)
            self._pac_ptr = 0

    def step(self, contact: ContactState, dt_s: float = 1e-3) -> np.ndarray | None:
        """Advance by one physics step; return the frame array if a frame is due, else None.

        The frame array has shape (n_sensors, spec.frame_len) and dtype spec.dtype; it is a new
        array each time, owned by the caller (:attr:`latest_frame` gives a copy of it).
        """
        # Hot path: every operand is a preallocated array of the same shape (numpy's broadcasting
        # and Python-float operands each cost more than the arithmetic on 5 sensors). The stages
        # write into the views of _views and read each other's results from there.
        dt_us, lag_gain, hp_gain, burst_decay, ss_prob, rate_gain = (self._coeff_cache.get(dt_s)
                                                                     or self._coeffs(dt_s))
        self._check_contact(contact)
        spec, k, v = self.spec, self._k, self._v
        # derived quantities first: a NaN anywhere shows in their sum before any state changes
        force = contact.normal_force_n * contact.in_contact
        vec = v.vec
        v.ft[...] = contact.tangential_force_tip_n
        v.velocity[...] = contact.sliding_velocity_tip_mps
        v.location[...] = contact.location_tip_m
        np.dot(vec * vec, k.ones3, v.squares)
        np.multiply(contact.friction_coefficient, force, v.limit)
        v.force4[...] = force
        if not math.isfinite(sum(v.squares.tolist()) + sum(v.limit.tolist())):
            raise self._not_finite(contact)
        np.sqrt(v.squares_ft_speed, v.ft_speed)

        t0 = self._t_us
        t1 = t0 + dt_us
        self._t_us = t1
        m = t1 * spec.pac_rate_hz // _US_PER_S - t0 * spec.pac_rate_hz // _US_PER_S
        if self._block_ptr >= self._gauss.shape[0] or self._pac_ptr + m > self._pac_stream.shape[0]:
            self._refill(m)
        block = self._block_ptr
        z = self._gauss[block]
        unif = self._unif[block]
        self._block_ptr = block + 1
        self._update_lags(k, v, lag_gain, hp_gain)
        self._update_vibration(k, v, rate_gain)
        sigma = self._pac_sigma(k, v, contact, burst_decay, ss_prob, unif, t0, t1)
        if m:
            self._add_pac_samples(v, m, sigma)
        # sample the channels whose rate ticks in this step; the others hold (Pdc and electrodes
        # tick with the frame, their noise is added with the frame's noise row)
        if t1 * spec.frame_rate_hz // _US_PER_S <= t0 * spec.frame_rate_hz // _US_PER_S:
            return None
        return self._sample_frame(z, block, t0, t1)

    def _update_lags(self, k: SimpleNamespace, v: SimpleNamespace, lag_gain: np.ndarray,
                     hp_gain: np.ndarray) -> None:
        """The first-order lags (Pdc rise, saturating in force; interface cooling; Tdc warm-up) and
        the high-passes (Pac, 10 Hz, of the pressure in Pac counts; Tac of the cooling). ``k`` and
        ``v`` are the constants and the views (passed: the hot path looks nothing up twice)."""
        np.multiply(v.speed_force, k.ff_scales, v.ff)  # the sliding speed and force terms (see _views)
        lag, target = self._lag, self._lag_target
        np.multiply(np.expm1(v.ff_exp), self._target_scale, v.target_force)
        step = np.subtract(target, lag, out=self._lag_step)
        step *= lag_gain
        lag += step
        x = v.lag_hp_in * k.hp_in_scale
        hp = self._hp
        hp += x
        hp -= self._hp_prev
        hp *= hp_gain
        self._hp_prev = x

    def _update_vibration(self, k: SimpleNamespace, v: SimpleNamespace, rate_gain: np.ndarray) -> None:
        """Friction utilisation u, Mindlin's q = (1-u)^(1/3), and from them the Pac vibration
        amplitudes (sliding texture, partial-slip precursor), the shear shift of the contact centre
        and the electrodes' force term, into the views."""
        np.maximum(v.limit_ft, k.tiny2, out=v.floors)
        u = np.minimum(v.ft_mag / v.limit_floor, k.one)
        q = np.cbrt(k.one - u, v.q)
        q2 = np.multiply(q, q, v.q2)
        # Pac vibration amplitudes at the reference force: sliding texture, partial-slip precursor;
        # both grow as powers: rows (v / slide_ref_speed)^slide_speed_exponent, g
        np.power(v.ff_vibration, k.vibration_exponents, v.vibration)
        slide = v.slide
        slide *= self._slide_gain
        # Lockstep: two polynomials in q take the same sequence of operations, one call per step does
        # both rows (x - y is x + (-y) and x + (-0.0) is x, exactly):
        #   precursor A w(u) = ((-A q^2 + 5A) q - 5A) q^2 + A,   w = 1 - 5 q^2 + 5 q^3 - q^5
        #                     = 6 [1 - (1-u)^(5/3) - (5u/6)(1 + (1-u)^(2/3))]
        #   Mindlin's tangential displacement, which drags the contact centre along Ft (electrodes):
        #   shift = min((1 - q^2) mu F shear_compliance, shear_shift_max) / |Ft|
        lock = np.multiply(q2, k.lock_mul, v.lock)
        lock += k.lock_add
        lock *= v.q_limit
        lock += k.lock_sub
        lock *= v.q2_shear
        pre = v.pre
        pre += k.a_pre
        # ... scaled by how fast the load changes: r = min(|du/dt| / ref_rate, 1)
        rate = np.subtract(u, self._prev_u, v.rate)
        np.abs(rate, rate)
        rate *= rate_gain
        self._prev_u = u
        np.add(v.ff_electrode, k.tiny, v.force_term)
        np.minimum(v.capped, k.caps, out=v.capped)  # shift, r and the electrodes' force term
        pre *= rate

    def _pac_sigma(self, k: SimpleNamespace, v: SimpleNamespace, contact: ContactState,
                   burst_decay: np.ndarray, ss_prob: np.ndarray, unif: np.ndarray, t0: int,
                   t1: int) -> np.ndarray:
        """The Pac noise level of this step: rest noise, texture and precursor vibration, and the
        bursts of stick-slip events and slip onsets (decaying)."""
        slide, g, pre = v.slide, v.g, v.pre
        slipping = contact.slip & contact.in_contact
        slip_list = slipping.tolist()
        if self._burst_live or any(slip_list):
            pre[slipping] = 0.0  # partial slip exists only while the contact as a whole sticks
            burst = self._burst
            burst *= burst_decay
            # stick-slip events and slip onsets are rare: their bursts are added only when one occurs
            lucky = unif < ss_prob
            if any(lucky.tolist()):
                burst += (lucky & (v.speed < k.stick_slip_speed) & slipping) * k.stick_slip_burst
            # an onset needs a contact that did not slide in the previous step (which set its
            # _last_slip_us to t0), so with the same sliding contacts as then there is none
            if slip_list != self._slip_list:
                onset = (self._last_slip_us < t0 - self._onset_min_stick_us) & slipping  # stuck long enough
                if any(onset.tolist()):
                    burst += onset * k.onset_burst
            self._last_slip_us[slipping] = t1
            # drop decayed bursts per sensor: one sensor's burst state must not depend on whether
            # another sensor keeps this branch running (observation locality)
            burst[burst < self.params.burst_floor_counts] = 0.0
            self._burst_live = max(burst.tolist()) > 0.0
            sigma = np.hypot(np.hypot(np.hypot(slide, pre) * g, self._pac_rest_std), burst)
        else:
            sigma = np.hypot(np.hypot(slide, pre) * g, self._pac_rest_std)
        self._slip_list = slip_list
        return sigma

    def _add_pac_samples(self, v: SimpleNamespace, m: int, sigma: np.ndarray) -> None:
        """The ``m`` Pac samples falling in this step (zero-order hold of the transient within the step)."""
        w = self._pac_w
        dst = self._pac_hist[w:w + m]
        tile = v.pac_tiles[m]  # sigma and the transient copied to m rows: nothing is broadcast
        tile[...] = sigma
        np.multiply(self._pac_stream[self._pac_ptr:self._pac_ptr + m], tile, dst)
        tile[...] = v.hp_pac
        dst += tile
        self._pac_w = w + m
        self._pac_ptr += m
        self._pac_new_count += m

    def _sample_frame(self, z: np.ndarray, block: int, t0: int, t1: int) -> np.ndarray:
        """The frame due at ``t1``: Pdc and the electrodes sampled, Tdc/Tac if their rate ticks, the
        newest Pac slots; then noise, quantisation and faults."""
        spec, v = self.spec, self._v
        np.add(self._pdc_now, v.lag_pdc, v.frame_pdc)
        self._electrodes()
        if t1 * spec.temperature_rate_hz // _US_PER_S > t0 * spec.temperature_rate_hz // _US_PER_S:
            p, zt = self.params, self._gauss_temp[block]
            v.frame_tdc[...] = self._tdc_base + v.lag_warm - p.tdc_counts_per_k * v.lag_cooling + zt[0]
            v.frame_tac[...] = self._tac_base + p.tac_counts_per_k * v.hp_tac + zt[1]
            self._pdc_now = self._pdc_offset + p.pdc_per_tdc_count * v.lag_warm  # drifts with temperature
        # the frame's Pac slots: the newest pac_slots samples; keep them as history
        w = self._pac_w
        v.frame_pac[...] = v.pac_newest_t[w]
        v.pac_kept[...] = v.frame_pac_t  # from the frame: a copy within _pac_hist checks for overlap
        self._pac_w = spec.pac_slots
        return self._quantize(self._frame_f, z, t1)

    def _electrodes(self) -> None:
        """Write the electrode values (float counts, noise-free) of the current contact into the frame."""
        k, v = self._k, self._v
        v.shift /= v.ft_floor  # the shear shift along Ft per newton of Ft (see step)
        # arithmetic on contiguous buffers only (on strided or broadcast operands it costs twice);
        # the results are copied into place, aug = (centre, |centre|^2, 1, ln(F/F_e))
        v.shift3[...] = v.shift_col
        centre = np.multiply(v.ft, v.shift3, v.centre)
        centre += v.location
        v.aug_center[...] = centre
        v.aug_center_sq[...] = np.dot(centre * centre, k.ones3)
        np.log(v.force_term, v.aug_log_force)
        # ln(k_i F / F_e) = -(|e_i - c|^2 - t^2) / (2 s^2) + ln(F / F_e): one product with the
        # precomputed rows (-2 e, 1, |e|^2 - t^2) / (-2 s^2) and 1
        arg = np.dot(self._center_aug, self._e_kernel, v.el_arg)
        np.exp(arg, arg)  # k_i F / F_e
        arg += self._log_z0
        np.exp(arg, arg)  # Z_i / divider = Z0_i / divider exp(k_i F / F_e)
        arg += self._el_one
        # E = 4095 / (1 + Z / divider)
        v.frame_electrodes[...] = np.divide(self._el_full_scale, arg, arg)

    def _quantize(self, frame: np.ndarray, z: np.ndarray, t1_us: int) -> np.ndarray:
        """Add this step's noise row, round, saturate, apply faults; return a new array."""
        q = np.add(frame, z, out=self._qbuf)
        if self._faulty:
            q = self._apply_noise_burst(q, t1_us)
        np.rint(q, out=q)
        np.minimum(q, self._count_max, out=q)  # np.clip costs 2.5x the pair on (5, 32)
        np.maximum(q, self._count_min, out=q)
        out = q.astype(self._dtype)
        if self._faulty:
            out = self._apply_faults(out)
        else:
            self._delivered = self._all_delivered
        self._latest = out
        self._pac_new_count_out = self._pac_new_count
        self._pac_new_count = 0
        return out

    def _apply_noise_burst(self, frame: np.ndarray, t1_us: int) -> np.ndarray:
        f = self._faults
        active = (f.burst_until_us >= t1_us) & (f.burst_std > 0)
        if not active.any():
            return frame
        noisy = frame + self._fault_rng.standard_normal(frame.shape) * (f.burst_std * active)[:, None]
        return noisy

    def _apply_faults(self, out: np.ndarray) -> np.ndarray:
        f = self._faults
        for key, held in f.stuck.items():
            if held is None:
                f.stuck[key] = held = int(out[key])
            out[key] = held
        delivered = ~f.silent
        out[f.silent] = 0
        if f.drop_probability.any():
            dropped = (self._fault_rng.random(self.n_sensors) < f.drop_probability) & ~f.silent
            out[dropped] = self._last[dropped]
            delivered &= ~dropped
        self._last[delivered] = out[delivered]
        self._delivered = delivered
        return out
