r"""BioTac / BioTac SP physics: per-fingertip contact state in, raw 12-bit counts out.

:class:`BioTacArray` simulates ``n_sensors`` sensors of one kind at once (one per fingertip,
vectorised across them). Call :meth:`BioTacArray.step` once per physics step (1 ms) with the
world's :class:`~fingers_marl.contact.ContactState`; it returns a frame array of shape
``(n_sensors, spec.frame_len)`` (dtype ``spec.dtype``) when the sensor delivers a frame (BioTac
every 10 ms, BioTac SP every 1 ms) and ``None`` otherwise. Frame layouts are in
:mod:`fingers_marl.sensors.specs`. Make a new array per episode: baselines are drawn at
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
    A_pr = precursor_rms w(u) g                                   partial-slip precursor
    B   <- B exp(-dt / burst_decay) + stick_slip_burst [event] + slip_onset_burst [onset]
           event: sliding, v < stick_slip_max_speed, with probability
           stick_slip_rate ss dt per step; onset: the contact starts to slide
    Pac  = Pac0 + h + sqrt(s_rest^2 + A_sl^2 + A_pr^2 + B^2) z,   z unit AR(1) noise at the Pac
           rate with lag-1 correlation pac_lag1_correlation (measured on the real recording)

Electrodes (impedance to the skin's ground; FACTS.md: Z = (4095/E - 1) 10 kOhm)::

    c    = location + Ft/|Ft| min(shear_compliance mu F (1 - (1-u)^(2/3)), shear_shift_max)
           contact centre dragged by shear: Mindlin's tangential displacement grows as the
           stick zone shrinks, so the pattern moves before gross slip
    k_i  = min(1, exp(-(|e_i - c|^2 - skin_thickness^2) / (2 electrode_spread^2)))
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
(Pdc0, Pac0, E0_i, Tdc0, Tac0), rest noise levels and the time since power-on are drawn per
sensor from the real ranges (:data:`fingers_marl.sensors.specs.REST_STATISTICS`). Channels are
sampled at their own rates (``spec.*_rate_hz``) and hold their last sample in between; the
internal states update every physics step. Every random draw comes from the generator given at
construction (faults from a child spawned from it, so switching a fault on does not change the
sensor noise). A still press (constant F, no sliding, u small) gives rest noise only on Pac
once the 10 Hz high-pass transient has decayed (about 50 ms).

Faults (switches): :meth:`~BioTacArray.set_dropped_frames`, :meth:`~BioTacArray.stick_channel`,
:meth:`~BioTacArray.noise_burst`, :meth:`~BioTacArray.set_silent`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.sensors.materials import SKIN_THERMAL_EFFUSIVITY, Material, resolve_materials
from fingers_marl.sensors.specs import COUNT_MAX, COUNT_MIN, SENSOR_SPECS, SensorSpec, get_sensor_spec

_US_PER_S = 1_000_000


@dataclass(frozen=True)
class ModelParameters:
    """Every constant of the model, with its source. Override any by ``dataclasses.replace``."""

    # --- transducer (FACTS.md section 2, SynTouch manual) ---
    pdc_pa_per_count: float = 36.5  # FACTS.md: Pdc 0.0365 kPa per count
    pac_pa_per_count: float = 0.37  # FACTS.md: Pac 0.37 Pa per count
    pac_highpass_hz: float = 10.0  # FACTS.md: Pac band 10..1040 Hz
    electrode_divider_ohm: float = 10e3  # FACTS.md: Z = (4095/E - 1) * 10 kOhm
    # --- Pdc against force ---
    # assumption: 600 counts at saturation and 8 N scale give +71 counts at 1 N and +317 at a firm
    # 6 N press, inside the recorded 150..480 count press rises (FACTS.md); the paper's targets
    # 20/50/80 counts are then 0.3/0.7/1.2 N, and contact detection at 8..10 counts is ~0.12 N.
    pdc_rise_max_counts: float = 600.0
    pdc_force_scale_n: float = 8.0
    pdc_lag_s: float = 0.005  # assumption: skin and fluid settle within a few ms
    pdc_per_tdc_count: float = 0.1  # assumption: FACTS.md "it drifts with temperature"
    # --- Pac vibration ---
    # calibrated: FACTS.md per-frame RMS while sliding over 20 materials, median ~110 counts; we
    # put that at the reference texture, 20 mm/s and 1 N (assumed typical exploration values)
    pac_slide_rms_counts: float = 110.0
    slide_ref_speed_mps: float = 0.02
    slide_speed_exponent: float = 0.5  # assumption: vibration grows sub-linearly with speed
    force_ref_n: float = 1.0
    force_exponent: float = 0.5  # assumption: vibration amplitude ~ sqrt(normal force)
    precursor_rms_counts: float = 60.0  # assumption: partial-slip micro-vibration at u -> 1
    stick_slip_max_speed_mps: float = 0.005  # assumption: stick-slip only at slow sliding
    stick_slip_rate_hz: float = 30.0  # assumption: tens of Hz for silicone on smooth surfaces
    stick_slip_burst_counts: float = 300.0  # assumption
    slip_onset_burst_counts: float = 400.0  # assumption: a burst when the whole contact lets go
    burst_decay_s: float = 0.005  # assumption: the skin rings for a few ms
    # --- electrodes ---
    skin_thickness_m: float = 2.5e-3  # assumption: 7.5 mm skin surface over a ~5 mm core (Lin 2013)
    electrode_spread_m: float = 3.0e-3  # assumption: about the electrode spacing (3.5 mm)
    # assumption: a firm 6 N press right over an electrode closes its gap to exp(-1.5): a drop of
    # about 1000..1700 counts from 2500..3300 (FACTS.md: to 500..2000 in recorded presses)
    electrode_force_scale_n: float = 4.0
    shear_compliance_m_per_n: float = 0.6e-3  # assumption: ~1.7 N/mm tangential skin stiffness
    shear_shift_max_m: float = 2.0e-3  # assumption: the skin cannot slide further over the core
    # --- temperature ---
    skin_above_ambient_k: float = 10.0  # assumption: the heater keeps the skin ~10 K above room
    contact_area_force_n: float = 1.0  # assumption: the heat-exchanging area saturates above ~1 N
    thermal_lag_s: float = 0.2  # assumption: skin and thermistor lag
    tac_highpass_s: float = 2.0  # assumption: Tac is Tdc AC-coupled
    tac_counts_per_k: float = 90.0  # calibrated: a steel contact moves Tac ~700 counts (FACTS 500..1000)
    tdc_counts_per_k: float = 25.0  # assumption
    tdc_warmup_counts: float = 200.0  # FACTS.md: Tdc warms by about 200 counts over the first hour
    tdc_warmup_tau_s: float = 1200.0  # assumption: "over the first hour" = 3 time constants
    max_time_since_power_on_s: float = 3600.0  # assumption: each sensor starts 0..1 h after power-on
    # --- implementation ---
    noise_block_steps: int = 256  # random draws are made in blocks of this many steps
    tiny_force_n: float = 1e-12  # guards divisions by a zero force


DEFAULT_PARAMETERS = ModelParameters()


@dataclass
class _Faults:
    drop_probability: np.ndarray
    stuck: dict = field(default_factory=dict)  # (sensor, channel) -> held count or None
    burst_std: np.ndarray = None
    burst_until_us: np.ndarray = None
    silent: np.ndarray = None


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
        n, sl, p = self.n_sensors, spec.channel_slices, params
        self._sl = sl
        n_e = spec.n_electrodes
        rest = spec.rest

        # --- per-instance rest values and noise (drawn from the real ranges) ---
        base = np.empty((n, spec.frame_len))
        base[:, sl["pdc"]] = rest.pdc_counts.draw(rng, (n, 1))
        base[:, sl["pac"]] = rest.pac_counts.draw(rng, (n, 1))
        base[:, sl["electrodes"]] = rest.electrode_counts.draw(rng, (n, n_e))
        base[:, sl["tdc"]] = rest.tdc_counts.draw(rng, (n, 1))
        base[:, sl["tac"]] = rest.tac_counts.draw(rng, (n, 1))
        self._base = base
        self._pac_std = rest.pac_noise_std.draw(rng, n)
        el_median = rest.electrode_noise_median_std.draw(rng, (n, 1))
        spread = rest.electrode_noise_median_std.high / rest.electrode_noise_median_std.low
        el_std = el_median * np.exp(rng.uniform(-0.5, 0.5, (n, n_e)) * np.log(spread) / 2)
        # noise columns of the Gaussian block: pdc, tdc, tac, electrodes...
        self._std = np.concatenate([
            rest.pdc_noise_std.draw(rng, (n, 1), log=True),
            rest.tdc_noise_std.draw(rng, (n, 1)),
            rest.tac_noise_std.draw(rng, (n, 1)),
            np.minimum(el_std, rest.electrode_noise_max_std),
        ], axis=1)
        age_s = rng.uniform(0.0, p.max_time_since_power_on_s, n)
        self._warm = p.tdc_warmup_counts * -np.expm1(-age_s / p.tdc_warmup_tau_s)
        self._warm0 = self._warm.copy()
        e0 = base[:, sl["electrodes"]]
        self._z0 = (COUNT_MAX / e0) - 1.0  # Z0 / divider resistance

        # --- geometry, precomputed for the electrode kernel ---
        e_pos = np.ascontiguousarray(spec.electrode_positions_m)
        self._e_pos_t = np.ascontiguousarray(e_pos.T)
        self._e_sq_minus_t2 = (e_pos**2).sum(axis=1) - p.skin_thickness_m**2
        self._inv_2s2 = 1.0 / (2.0 * p.electrode_spread_m**2)

        # --- materials ---
        self.set_material(material)

        # --- dynamic state ---
        self._t_us = 0
        self._pdc_force = np.zeros(n)
        self._pac_x_prev = np.zeros(n)
        self._pac_hp = np.zeros(n)
        self._burst = np.zeros(n)
        self._prev_slip = np.zeros(n, dtype=bool)
        self._cool = np.zeros(n)
        self._tac_hp = np.zeros(n)
        self._cool_prev = np.zeros(n)
        self._frame_f = base.copy()  # float frame: sampled values, held between samples
        self._max_new = self._pac_samples_between(0, spec.frame_period_us) + 1
        self._pac_hist = np.repeat(base[:, sl["pac"]][:, :1], spec.pac_slots + self._max_new, axis=1)
        self._pac_new_count = 0
        self._qbuf = np.empty((n, spec.frame_len))
        self._out = np.zeros((n, spec.frame_len), dtype=spec.dtype)
        self._last = np.zeros((n, spec.frame_len), dtype=spec.dtype)
        self._delivered = np.zeros(n, dtype=bool)
        self._have_frame = False
        # noise blocks
        self._rho = rest.pac_lag1_correlation
        self._ar_zi = np.zeros((n, 1))
        self._pac_stream = np.empty((n, 0))
        self._pac_ptr = 0
        self._gauss = np.empty((0, n, 3 + n_e))
        self._unif = np.empty((0, n))
        self._block_ptr = 0
        self._coeff_cache: dict[int, tuple] = {}
        self.clear_faults()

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
        return self._delivered.copy()

    @property
    def pac_new_count(self) -> int:
        """How many of the latest frame's Pac slots are new samples (the rest repeat older ones)."""
        return self._pac_new_count

    @property
    def latest_frame(self) -> np.ndarray | None:
        """The latest frame returned by :meth:`step` (a copy), or None before the first."""
        return self._out.copy() if self._have_frame else None

    def set_material(self, material: str | Material | Sequence[str | Material]) -> None:
        """What each sensor touches from now on (one name/Material, or one per sensor)."""
        mats = resolve_materials(material, self.n_sensors)
        self.materials = tuple(mats)
        self._tex = np.array([m.texture_gain for m in mats])
        self._ss = np.array([m.stick_slip_gain for m in mats])
        e = np.array([m.thermal_effusivity for m in mats])
        self._phi = e / (e + SKIN_THERMAL_EFFUSIVITY)

    # ------------------------------------------------------------------ faults
    def clear_faults(self) -> None:
        """Switch every fault off."""
        n = self.n_sensors
        self._faults = _Faults(drop_probability=np.zeros(n), burst_std=np.zeros(n),
                               burst_until_us=np.zeros(n, dtype=np.int64), silent=np.zeros(n, dtype=bool))

    def set_dropped_frames(self, probability: float, sensors: Sequence[int] | None = None) -> None:
        """Each frame of ``sensors`` (default all) is lost with ``probability``.

        A lost frame repeats that sensor's last delivered frame and its :attr:`delivered` is False.
        """
        if not 0.0 <= probability <= 1.0:
            raise FingersMarlError(f"probability={probability!r} is not allowed; it must be in [0, 1]")
        self._faults.drop_probability[self._sensor_index(sensors)] = probability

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

    def noise_burst(self, sensor: int, std_counts: float, duration_s: float) -> None:
        """Add white noise of ``std_counts`` to every channel of ``sensor`` for ``duration_s``."""
        s = self._sensor_index([sensor])
        if not (std_counts >= 0 and duration_s >= 0):
            raise FingersMarlError(f"std_counts={std_counts!r}, duration_s={duration_s!r} are not allowed; "
                                   "both must be >= 0")
        self._faults.burst_std[s] = std_counts
        self._faults.burst_until_us[s] = self._t_us + round(duration_s * _US_PER_S)

    def set_silent(self, sensor: int, silent: bool = True) -> None:
        """A silent sensor reads 0 on every channel (as the unplugged sensors of the real recording
        do on Pac, Tdc and the electrodes) and is not :attr:`delivered`."""
        self._faults.silent[self._sensor_index([sensor])] = bool(silent)

    def _sensor_index(self, sensors) -> np.ndarray:
        if sensors is None:
            return np.arange(self.n_sensors)
        idx = np.asarray(list(sensors))
        if idx.size == 0 or idx.dtype.kind not in "iu" or idx.min() < 0 or idx.max() >= self.n_sensors:
            raise FingersMarlError(
                f"sensors={list(sensors)!r} is not allowed; give indices in 0..{self.n_sensors - 1}")
        return idx

    # ------------------------------------------------------------------ stepping
    def _pac_samples_between(self, t0_us: int, t1_us: int) -> int:
        r = self.spec.pac_rate_hz
        return t1_us * r // _US_PER_S - t0_us * r // _US_PER_S

    def _coeffs(self, dt_s: float) -> tuple:
        """Filter coefficients for one step of ``dt_s`` (cached per step length)."""
        dt_us = round(dt_s * _US_PER_S) if dt_s == dt_s else 0
        cached = self._coeff_cache.get(dt_us)
        if cached is not None:
            return cached
        period = self.spec.frame_period_us
        if not (1 <= dt_us <= period and abs(dt_us - dt_s * _US_PER_S) < 1e-6):
            raise FingersMarlError(
                f"dt_s={dt_s!r} is not allowed; it must be a whole number of microseconds in "
                f"(0, {period / _US_PER_S}] (one frame period)")
        p, dt = self.params, dt_us / _US_PER_S
        tau_pac = 1.0 / (2.0 * np.pi * p.pac_highpass_hz)
        coeffs = (
            dt_us,
            -np.expm1(-dt / p.pdc_lag_s),
            tau_pac / (tau_pac + dt),
            np.exp(-dt / p.burst_decay_s),
            p.stick_slip_rate_hz * dt,
            -np.expm1(-dt / p.thermal_lag_s),
            p.tac_highpass_s / (p.tac_highpass_s + dt),
            -np.expm1(-dt / p.tdc_warmup_tau_s),
        )
        self._coeff_cache[dt_us] = coeffs
        return coeffs

    def _validate(self, contact: ContactState) -> None:
        if not isinstance(contact, ContactState):
            raise FingersMarlError(f"contact={type(contact).__name__} is not allowed; pass a ContactState")
        n = self.n_sensors
        f = contact.normal_force_n
        if f.shape != (n,):
            raise FingersMarlError(
                f"contact has {f.shape[0] if f.ndim else 0} tips (normal_force_n shape {f.shape}); "
                f"this BioTacArray has n_sensors={n}")
        if not f.min() >= 0.0:  # also catches NaN
            raise FingersMarlError(
                f"contact.normal_force_n={f.tolist()!r} is not allowed; it must be finite and >= 0")
        for name in ("tangential_force_tip_n", "location_tip_m", "normal_tip", "sliding_velocity_tip_mps"):
            a = getattr(contact, name)
            if a.shape != (n, 3):
                raise FingersMarlError(f"contact.{name} has shape {a.shape}; expected ({n}, 3)")
        if contact.friction_coefficient.shape != (n,) or contact.in_contact.shape != (n,) \
                or contact.slip.shape != (n,):
            raise FingersMarlError(f"contact.friction_coefficient, in_contact and slip must have shape ({n},)")
        total = (f.sum() + contact.tangential_force_tip_n.sum() + contact.location_tip_m.sum()
                 + contact.sliding_velocity_tip_mps.sum() + contact.friction_coefficient.sum())
        if not np.isfinite(total):
            bad = [k for k in ("tangential_force_tip_n", "location_tip_m", "sliding_velocity_tip_mps",
                               "friction_coefficient") if not np.isfinite(getattr(contact, k)).all()]
            raise FingersMarlError(f"contact.{', '.join(bad) or 'normal_force_n'} holds NaN or inf; "
                                   "every value must be finite")

    def _refill(self, m_needed: int) -> None:
        """Draw the next block of noise (all from the generator, in a fixed order)."""
        p, n = self.params, self.n_sensors
        b = p.noise_block_steps
        if self._block_ptr >= self._gauss.shape[0]:
            self._gauss = self._rng.standard_normal((b, n, self._gauss.shape[2]))
            self._unif = self._rng.random((b, n))
            self._block_ptr = 0
        if self._pac_ptr + m_needed > self._pac_stream.shape[1]:
            rest = self._pac_stream[:, self._pac_ptr:]
            count = b * self._max_new
            w = self._rng.standard_normal((n, count)) * np.sqrt(1.0 - self._rho**2)
            ar, self._ar_zi = lfilter([1.0], [1.0, -self._rho], w, axis=1, zi=self._ar_zi)
            self._pac_stream = np.concatenate([rest, ar], axis=1)
            self._pac_ptr = 0

    def step(self, contact: ContactState, dt_s: float = 1e-3) -> np.ndarray | None:
        """Advance by one physics step; return the frame array if a frame is due, else None."""
        c = self._coeffs(dt_s)
        self._validate(contact)
        dt_us, a_pdc, a_hp, burst_decay, ss_prob, a_th, a_tac, a_warm = c
        p, spec, sl = self.params, self.spec, self._sl
        t0 = self._t_us
        t1 = t0 + dt_us
        self._t_us = t1
        m = self._pac_samples_between(t0, t1)
        self._refill(m)
        z = self._gauss[self._block_ptr]
        unif = self._unif[self._block_ptr]
        self._block_ptr += 1

        in_contact = contact.in_contact
        force = np.where(in_contact, contact.normal_force_n, 0.0)

        # Pdc: saturating rise, lagged
        target = np.expm1(force * (-1.0 / p.pdc_force_scale_n))
        target *= -p.pdc_rise_max_counts
        self._pdc_force += a_pdc * (target - self._pdc_force)

        # Pac transient: 10 Hz high-pass of the pressure, in Pac counts
        x = self._pdc_force * (p.pdc_pa_per_count / p.pac_pa_per_count)
        self._pac_hp = a_hp * (self._pac_hp + x - self._pac_x_prev)
        self._pac_x_prev = x

        # friction utilisation and sliding speed
        ft = contact.tangential_force_tip_n
        ft_mag = np.sqrt(np.einsum("ij,ij->i", ft, ft))
        limit = contact.friction_coefficient * force
        u = np.minimum(ft_mag / np.maximum(limit, p.tiny_force_n), 1.0)
        sv = contact.sliding_velocity_tip_mps
        speed = np.sqrt(np.einsum("ij,ij->i", sv, sv))
        g = (force * (1.0 / p.force_ref_n)) ** p.force_exponent

        # Pac vibration: texture sliding, partial-slip precursor, stick-slip and onset bursts
        slide = (speed * (1.0 / p.slide_ref_speed_mps)) ** p.slide_speed_exponent
        slide *= self._tex * g
        slide *= p.pac_slide_rms_counts
        q2 = np.cbrt(1.0 - u) ** 2  # (1-u)^(2/3)
        w = 6.0 * (1.0 - q2 * q2 * np.cbrt(1.0 - u) - (5.0 / 6.0) * u * (1.0 + q2))
        pre = np.maximum(w, 0.0) * g
        pre *= p.precursor_rms_counts
        slipping = contact.slip & in_contact
        event = slipping & (speed < p.stick_slip_max_speed_mps) & (unif < ss_prob * self._ss)
        onset = slipping & ~self._prev_slip
        self._prev_slip = slipping
        self._burst *= burst_decay
        self._burst += event * p.stick_slip_burst_counts + onset * p.slip_onset_burst_counts
        sigma = np.sqrt(self._pac_std**2 + slide**2 + pre**2 + self._burst**2)

        # Pac samples of this step (zero-order hold of the transient within the step)
        if m:
            hist = self._pac_hist
            hist[:, :-m] = hist[:, m:]
            new = self._pac_stream[:, self._pac_ptr:self._pac_ptr + m] * sigma[:, None]
            new += (self._base[:, sl["pac"].start] + self._pac_hp)[:, None]
            hist[:, -m:] = new
            self._pac_ptr += m
            self._pac_new_count = min(self._pac_new_count + m, spec.pac_slots)

        # temperature states (every step)
        cool_target = force * (-1.0 / p.contact_area_force_n)
        cool_target = np.expm1(cool_target, out=cool_target)
        cool_target *= -p.skin_above_ambient_k * self._phi
        self._cool += a_th * (cool_target - self._cool)
        self._tac_hp = a_tac * (self._tac_hp + self._cool - self._cool_prev)
        self._cool_prev = self._cool.copy()
        self._warm += a_warm * (p.tdc_warmup_counts - self._warm)

        # sample the channels whose rate ticks in this step
        frame = self._frame_f
        if self._ticks(spec.pdc_rate_hz, t0, t1):
            frame[:, 0] = (self._base[:, 0] + self._pdc_force
                           + p.pdc_per_tdc_count * (self._warm - self._warm0) + self._std[:, 0] * z[:, 0])
        if self._ticks(spec.electrode_rate_hz, t0, t1):
            frame[:, sl["electrodes"]] = self._electrodes(contact, force, ft, ft_mag, limit, u, z)
        if self._ticks(spec.temperature_rate_hz, t0, t1):
            frame[:, sl["tdc"].start] = (self._base[:, sl["tdc"].start] + self._warm
                                         - p.tdc_counts_per_k * self._cool + self._std[:, 1] * z[:, 1])
            frame[:, sl["tac"].start] = (self._base[:, sl["tac"].start] + p.tac_counts_per_k * self._tac_hp
                                         + self._std[:, 2] * z[:, 2])
        if not self._ticks(spec.frame_rate_hz, t0, t1):
            return None
        frame[:, sl["pac"]] = self._pac_hist[:, -spec.pac_slots:]
        out = self._quantise(frame, t1)
        self._pac_new_count = 0
        return out

    @staticmethod
    def _ticks(rate_hz: int, t0_us: int, t1_us: int) -> bool:
        return t1_us * rate_hz // _US_PER_S > t0_us * rate_hz // _US_PER_S

    def _electrodes(self, contact, force, ft, ft_mag, limit, u, z) -> np.ndarray:
        """Electrode values (float counts) for the current contact."""
        p = self.params
        # Mindlin tangential displacement (1 - (1-u)^(2/3)) drags the contact centre along Ft
        shift = np.minimum(p.shear_compliance_m_per_n * limit * (1.0 - np.cbrt(1.0 - u) ** 2),
                           p.shear_shift_max_m)
        centre = contact.location_tip_m + ft * (shift / np.maximum(ft_mag, p.tiny_force_n))[:, None]
        # |e - c|^2 - t^2 = |e|^2 - t^2 - 2 c.e + |c|^2
        d2 = centre @ self._e_pos_t
        d2 *= -2.0
        d2 += self._e_sq_minus_t2
        d2 += np.einsum("ij,ij->i", centre, centre)[:, None]
        k = np.exp(np.maximum(d2, 0.0) * -self._inv_2s2)
        k *= (force * (1.0 / p.electrode_force_scale_n))[:, None]
        np.exp(k, out=k)
        k *= self._z0
        k += 1.0
        e = COUNT_MAX / k
        e += self._std[:, 3:] * z[:, 3:]
        return e

    def _quantise(self, frame: np.ndarray, t1_us: int) -> np.ndarray:
        """Round, saturate, apply faults, remember what was delivered; return a copy."""
        f = self._faults
        q = self._qbuf
        np.copyto(q, frame)
        if f.burst_std.any():
            active = (f.burst_until_us >= t1_us) & (f.burst_std > 0)
            if active.any():
                noise = self._fault_rng.standard_normal(q.shape) * f.burst_std[:, None]
                q[active] += noise[active]
        np.rint(q, out=q)
        np.clip(q, COUNT_MIN, COUNT_MAX, out=q)
        out = self._out
        np.copyto(out, q, casting="unsafe")
        for key in f.stuck:
            s, ch = key
            if f.stuck[key] is None:
                f.stuck[key] = int(out[s, ch])
            out[s, ch] = f.stuck[key]
        delivered = ~f.silent
        out[f.silent] = 0
        if f.drop_probability.any():
            dropped = self._fault_rng.random(self.n_sensors) < f.drop_probability
            dropped &= ~f.silent
            out[dropped] = self._last[dropped]
            delivered &= ~dropped
        self._last[delivered] = out[delivered]
        self._delivered = delivered
        self._have_frame = True
        return out.copy()
