"""Slip features phi(x_{t-tau_H+1..t}) from raw sensor frames, in batch (training) and per frame (control).

The paper predicts the label at t + tau_f from features of the last tau_H frames (Veiga & Peters,
"Slip Prediction"; docs/sources.md section 3). Feature kinds:

============  ====================================================================  ===============
kind          vector (g = grounded frame, g_t the newest)                            length
============  ====================================================================  ===============
raw           g_t                                                                    L
raw_delta     g_t, g_t - g_{t-1}   (the paper's online choice)                       2 L
window        g_t, g_t - g_{t-1}, g_{t-1} - g_{t-2}, ..., over tau_H frames          tau_H L
pac_band      g_t, g_t - g_{t-1}, Pac band amplitude per sub-band and in 30..200 Hz  2 L + bands + 1
============  ====================================================================  ===============

Grounding subtracts each finger's own rest baseline from the pressure and deformation channels
(paper, Tactile Training Data: "all sensor values concerning either pressure or finger deformation
are grounded"), so the nominal fluid pressure of one sensor cannot correlate with slip.

Exactness, on purpose: the baseline is rounded to 1/16 count and the Pac band uses integer DFT
coefficients that sum to zero, so every feature is a multiple of 1/16 count computed with exact
(integer-valued) arithmetic or element-wise IEEE operations only. Hence (1) the per-frame updater
gives bitwise the batch function's vector, and (2) every feature is exact in float32, so a forest
run by onnxruntime in float32 takes the same branches as scikit-learn.

Frames before the first one are taken equal to the first frame (causal edge padding): deltas and
band amplitudes start at exactly 0.

Recordings that carry only some channels (a real BioTac SP log of its electrodes only, or Pdc and Pac
only) keep the sensor's frame layout, the absent channels filled with zeros; ``FeatureConfig.channels``
names the channels the features are made of, so the feature vector holds only those (the frame
layout, and so the control loop's frames, stay the same). ``FeatureConfig.frame_rate_hz`` is the
frame rate of the data (a real recording's own, None: the sensor's nominal rate): tau_H and tau_f
count frames at that rate, and the Pac band's frequencies are in hertz at it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.spec.sensors import CHANNELS, get_sensor_spec

FEATURE_KINDS: tuple[str, ...] = ("raw", "raw_delta", "window", "pac_band")
#: default history per kind, frames (raw and raw_delta have a fixed history)
DEFAULT_TAU_H: dict[str, int] = {"raw": 1, "raw_delta": 2, "window": 5, "pac_band": 5}
#: the spectral baseline's band (docs/sources.md section 3: "30..200 Hz band energy, after Fishel")
PAC_BAND_HZ: tuple[float, float] = (30.0, 200.0)
#: sub-bands reported beside the whole band (assumption: three octave-ish slices of 30..200 Hz)
PAC_SUB_BANDS_HZ: tuple[tuple[float, float], ...] = ((30.0, 60.0), (60.0, 100.0), (100.0, 200.0))
#: channels grounded by default: pressure and deformation (paper, Tactile Training Data)
GROUNDED_CHANNELS: tuple[str, ...] = ("pdc", "pac", "electrodes")
#: every channel of a frame, in frame order: the features use all of them unless told
ALL_CHANNELS: tuple[str, ...] = CHANNELS
#: grounded values are multiples of this (counts): exact in float32 below 2**19 counts
FEATURE_QUANTUM_COUNTS: float = 1.0 / 16.0
_QUANTUM_INV = 16.0
#: integer scale of the DFT coefficients (2**12): dot products stay exact in float64
_DFT_SCALE = 4096.0


def resolve_spec(sensor: Any) -> Any:
    """A sensor spec from a name ("biotac", "biotac_sp") or a spec object (returned as is).

    A spec needs ``name``, ``frame_len``, ``channel_slices`` (pdc, pac, electrodes, tdc, tac),
    ``frame_rate_hz`` and ``pac_rate_hz``, as ``fingers_marl.spec.sensors`` provides.
    """
    if not isinstance(sensor, str):
        return sensor
    return get_sensor_spec(sensor)


def quantize_counts(values: np.ndarray) -> np.ndarray:
    """Round to the feature quantum (1/16 count), so grounded values are exact in float32."""
    return np.rint(np.asarray(values, dtype=np.float64) * _QUANTUM_INV) / _QUANTUM_INV


@dataclass(frozen=True)
class FeatureConfig:
    """Which features and over how many frames: tau_h_frames=None takes the kind's default."""

    kind: str = "raw_delta"
    tau_h_frames: int | None = None
    band_hz: tuple[float, float] = PAC_BAND_HZ
    sub_bands_hz: tuple[tuple[float, float], ...] = PAC_SUB_BANDS_HZ
    grounded_channels: tuple[str, ...] = GROUNDED_CHANNELS
    channels: tuple[str, ...] = ALL_CHANNELS  # the channels the features are made of
    frame_rate_hz: float | None = None  # the data's frame rate; None: the sensor's nominal one

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, FEATURE_KINDS)
        tau = DEFAULT_TAU_H[self.kind] if self.tau_h_frames is None else int(self.tau_h_frames)
        fixed = {"raw": 1, "raw_delta": 2}
        if self.kind in fixed and tau != fixed[self.kind]:
            raise FingersMarlError(
                f"tau_h_frames={self.tau_h_frames!r} is not allowed for kind={self.kind!r}; "
                f"it uses exactly {fixed[self.kind]} frame(s) (use kind='window' for longer histories)"
            )
        if tau < 1:
            raise FingersMarlError(f"tau_h_frames={self.tau_h_frames!r} is not allowed; it must be >= 1")
        if self.kind == "pac_band" and tau < 2:
            raise FingersMarlError(f"tau_h_frames={tau} is not allowed for kind='pac_band'; it must be >= 2")
        object.__setattr__(self, "tau_h_frames", tau)
        for ch in self.grounded_channels:
            check_choice("grounded_channels", ch, ALL_CHANNELS)
        if not self.channels:
            raise FingersMarlError(f"channels=() is not allowed; name at least one of {list(ALL_CHANNELS)}")
        for ch in self.channels:
            check_choice("channels", ch, ALL_CHANNELS)
        object.__setattr__(self, "channels", tuple(c for c in ALL_CHANNELS if c in self.channels))
        if self.kind == "pac_band" and "pac" not in self.channels:
            raise FingersMarlError(
                f"kind='pac_band' needs the 'pac' channel; channels={list(self.channels)} has none "
                "(use kind='raw_delta' or 'window')"
            )
        if self.frame_rate_hz is not None:
            rate = float(self.frame_rate_hz)
            if not (np.isfinite(rate) and rate > 0):
                raise FingersMarlError(f"frame_rate_hz={self.frame_rate_hz!r} is not allowed; it must be > 0")
            object.__setattr__(self, "frame_rate_hz", rate)

    @property
    def tau_h(self) -> int:
        return int(self.tau_h_frames)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "tau_h_frames": self.tau_h,
            "band_hz": list(self.band_hz),
            "sub_bands_hz": [list(b) for b in self.sub_bands_hz],
            "grounded_channels": list(self.grounded_channels),
            "channels": list(self.channels),
            "frame_rate_hz": self.frame_rate_hz,
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> FeatureConfig:
        return FeatureConfig(
            kind=d["kind"],
            tau_h_frames=int(d["tau_h_frames"]),
            band_hz=tuple(d["band_hz"]),
            sub_bands_hz=tuple(tuple(b) for b in d["sub_bands_hz"]),
            grounded_channels=tuple(d["grounded_channels"]),
            channels=tuple(d.get("channels", ALL_CHANNELS)),  # model files before channel subsets
            frame_rate_hz=d.get("frame_rate_hz"),
        )


#: the paper's online feature set (raw frame plus its delta), a shared immutable default
RAW_DELTA = FeatureConfig("raw_delta")


@dataclass(frozen=True)
class _PacBank:
    """Integer DFT coefficients (Hann-windowed, zero-sum) for the band bins of a Pac window."""

    slots: slice  # which frame indices feed the Pac series (the newest n_used slots)
    n_used: int  # Pac samples per frame used
    coefs: np.ndarray  # (n_samples, 2 * n_bins), integer-valued float64: cos, sin per bin
    bands: tuple[tuple[int, ...], ...]  # bin indices of each sub-band, then of the whole band
    amplitude_scale: float  # sqrt(power) * this = band RMS in counts
    sample_rate_hz: float


def frame_rate_of(spec: Any, config: FeatureConfig) -> float:
    """The frame rate the features count frames at: the data's (``config.frame_rate_hz``) or the
    sensor's nominal one."""
    return float(config.frame_rate_hz) if config.frame_rate_hz is not None else float(spec.frame_rate_hz)


def _pac_bank(spec: Any, config: FeatureConfig) -> _PacBank:
    """Design the DFT over the last tau_H frames' Pac samples, at the sensor's own Pac rate.

    A frame carries ``pac_slots`` samples, oldest first; the BioTac's 22 are exactly the samples of
    its 10 ms frame (2.2 kHz), the SP's 5 slots hold the 5 newest samples of a 4.545 kHz stream, of
    which only 4 or 5 are new. Using the newest floor(pac_rate / frame_rate) slots of each frame
    keeps only new samples (22 for the BioTac, 4 for the SP); spread over the frame they make a
    series at n_used * frame_rate (2.2 kHz, 4 kHz), off by at most one sample period per frame.
    """
    pac = spec.channel_slices["pac"]
    n_slots = pac.stop - pac.start
    frame_rate = frame_rate_of(spec, config)
    per_frame = float(spec.pac_rate_hz) / frame_rate
    if per_frame >= n_slots + 1:
        raise FingersMarlError(
            f"sensor {spec.name!r} at frame_rate_hz={frame_rate:g}: {per_frame:.1f} Pac samples arrive per "
            f"frame but a frame carries {n_slots}, so the Pac series has gaps and no band can be measured; "
            "use kind='raw_delta' or 'window', or record at a rate where a frame holds every Pac sample"
        )
    n_used = max(1, min(n_slots, int(per_frame)))
    slots = slice(pac.stop - n_used, pac.stop)
    n = n_used * config.tau_h
    rate_hz = float(n_used * frame_rate)
    freqs = np.arange(n // 2 + 1) * rate_hz / n
    band_lo, band_hi = config.band_hz
    bins: list[int] = []
    sub_bins: list[tuple[int, ...]] = []
    for lo, hi in config.sub_bands_hz:
        idx = tuple(int(k) for k in np.nonzero((freqs >= lo) & (freqs < hi) & (freqs > 0))[0])
        if not idx:
            need = int(np.ceil(rate_hz / (hi - lo) / n_used))
            raise FingersMarlError(
                f"tau_h_frames={config.tau_h} is too short for the Pac sub-band {lo:g}..{hi:g} Hz on "
                f"sensor {spec.name!r} (frequency resolution {rate_hz / n:.1f} Hz); "
                f"use tau_h_frames >= {need}"
            )
        sub_bins.append(idx)
    band_bins = [int(k) for k in np.nonzero((freqs >= band_lo) & (freqs < band_hi) & (freqs > 0))[0]]
    # the DFT covers the whole band and every sub-band (sub-bands may lie outside the whole band)
    bins = sorted(set(band_bins).union(*sub_bins))
    window = np.hanning(n + 2)[1:-1]  # no zero end-points: every sample counts
    t = np.arange(n)
    cols = []
    for k in bins:
        for trig in (np.cos, np.sin):
            c = np.rint(_DFT_SCALE * window * trig(2.0 * np.pi * k * t / n))
            c[np.argmax(np.abs(c))] -= c.sum()  # zero-sum: a constant offset gives exactly 0
            cols.append(c)
    coefs = np.ascontiguousarray(np.stack(cols, axis=1))
    pos = {k: i for i, k in enumerate(bins)}
    bands = tuple(tuple(pos[k] for k in idx) for idx in sub_bins) + (tuple(pos[k] for k in band_bins),)
    scale = float(np.sqrt(2.0 / (n * np.sum(window**2))) / _DFT_SCALE)
    return _PacBank(slots, n_used, coefs, bands, scale, rate_hz)


def _band_amplitudes(
    reim: np.ndarray,
    bank: _PacBank,
    out: np.ndarray,
    sq: np.ndarray | None = None,
    power: np.ndarray | None = None,
) -> None:
    """Band RMS (counts, quantised) from DFT real/imag parts; element-wise ops in a fixed order.

    ``reim`` (..., 2 * n_bins); ``out`` (..., n_bands + 1); ``sq`` and ``power`` optional scratch of
    reim's shape and half of it. Shared by batch and per-frame code so both add the same numbers in
    the same order.
    """
    sq = np.multiply(reim, reim, out=sq)
    power = np.add(sq[..., 0::2], sq[..., 1::2], out=power)
    for j, idx in enumerate(bank.bands):
        acc = power[..., idx[0]].copy() if power.ndim > 1 else power[idx[0]]
        for k in idx[1:]:
            acc = acc + power[..., k]
        out[..., j] = acc
    np.sqrt(out, out=out)
    np.multiply(out, bank.amplitude_scale * _QUANTUM_INV, out=out)
    np.rint(out, out=out)
    np.divide(out, _QUANTUM_INV, out=out)


class FeatureExtractor:
    """Features of one sensor type: ``batch`` for training, ``incremental`` for the control loop."""

    def __init__(self, sensor: Any, config: FeatureConfig = FeatureConfig()) -> None:
        self.spec = resolve_spec(sensor)
        self.config = config
        self.frame_len = int(self.spec.frame_len)
        self.tau_h = config.tau_h
        self._pac = _pac_bank(self.spec, config) if config.kind == "pac_band" else None
        n_deltas = {"raw": 0, "raw_delta": 1, "window": self.tau_h - 1, "pac_band": 1}[config.kind]
        self.n_deltas = n_deltas
        n_bands = len(config.sub_bands_hz) + 1 if self._pac is not None else 0
        self.n_bands = n_bands
        self.frame_rate_hz = frame_rate_of(self.spec, config)
        self.full_dim = self.frame_len * (1 + n_deltas) + n_bands
        self._keep = self._kept_columns()
        self.dim = self.full_dim if self._keep is None else int(self._keep.size)
        names = self._names()
        self.names = names if self._keep is None else tuple(names[i] for i in self._keep)

    def _kept_columns(self) -> np.ndarray | None:
        """Indices of the full feature vector that come from ``config.channels`` (None: all of them).

        Every raw and delta block follows the frame layout; the Pac bands belong to "pac"."""
        used = np.zeros(self.frame_len, dtype=bool)
        for ch in self.config.channels:
            used[self.spec.channel_slices[ch]] = True
        if used.all():
            return None
        mask = np.concatenate([np.tile(used, 1 + self.n_deltas), np.ones(self.n_bands, dtype=bool)])
        return np.flatnonzero(mask)

    @property
    def sensor_name(self) -> str:
        return str(self.spec.name)

    def _channel_names(self) -> list[str]:
        names = getattr(self.spec, "channel_names", None)
        if names is not None and len(names) == self.frame_len:
            return list(names)
        out = [f"c{i}" for i in range(self.frame_len)]
        for ch, sl in self.spec.channel_slices.items():
            for i in range(sl.start, sl.stop):
                out[i] = ch if sl.stop - sl.start == 1 else f"{ch}_{i - sl.start}"
        return out

    def _names(self) -> tuple[str, ...]:
        base = self._channel_names()
        names = list(base)
        for k in range(self.n_deltas):
            names += [f"d{k}_{c}" for c in base]
        if self._pac is not None:
            names += [f"pac_band_{lo:g}_{hi:g}hz" for lo, hi in self.config.sub_bands_hz]
            names.append(f"pac_band_{self.config.band_hz[0]:g}_{self.config.band_hz[1]:g}hz")
        return tuple(names)

    def column(self, name: str) -> int:
        """Index of the feature called ``name`` (e.g. "pdc", "pac_band_30_200hz")."""
        check_choice("feature name", name, self.names)
        return self.names.index(name)

    @property
    def band_column(self) -> int:
        """Index of the whole-band (30..200 Hz) Pac amplitude; pac_band features only."""
        if self._pac is None:
            raise FingersMarlError(f"kind={self.config.kind!r} has no Pac band column; use kind='pac_band'")
        return self.dim - 1

    def grounding_vector(self, baseline_counts: np.ndarray) -> np.ndarray:
        """(L,) the values subtracted from a frame: the quantised rest baseline on grounded channels."""
        base = np.asarray(baseline_counts, dtype=np.float64)
        if base.shape != (self.frame_len,):
            raise FingersMarlError(
                f"baseline_counts has shape {base.shape}; expected ({self.frame_len},) "
                f"for sensor {self.sensor_name!r}"
            )
        g = np.zeros(self.frame_len)
        for ch in self.config.grounded_channels:
            sl = self.spec.channel_slices[ch]
            g[sl] = quantize_counts(base[sl])
        return g

    def metadata(self) -> dict[str, Any]:
        d = self.config.to_dict()
        d.update({"sensor": self.sensor_name, "frame_len": self.frame_len, "dim": self.dim,
                  "frame_rate_hz": self.frame_rate_hz})
        if self._pac is not None:
            d["pac_sample_rate_hz"] = self._pac.sample_rate_hz
            d["pac_samples_per_frame_used"] = self._pac.n_used
        return d

    def batch(self, frames_counts: np.ndarray, baseline_counts: np.ndarray) -> np.ndarray:
        """(T, L) raw counts of one trial -> (T, dim) float64 features, row t from frames <= t."""
        frames = np.asarray(frames_counts)
        if frames.ndim != 2 or frames.shape[1] != self.frame_len:
            raise FingersMarlError(
                f"frames_counts has shape {frames.shape}; expected (T, {self.frame_len}) "
                f"for sensor {self.sensor_name!r}"
            )
        n_t = frames.shape[0]
        out = np.empty((n_t, self.full_dim))
        if n_t == 0:
            return out[:, : self.dim]
        length = self.frame_len
        g = frames.astype(np.float64) - self.grounding_vector(baseline_counts)
        out[:, :length] = g
        hist = max(self.tau_h, 1 + self.n_deltas)
        padded = np.concatenate([np.repeat(g[:1], hist - 1, axis=0), g], axis=0)
        for k in range(self.n_deltas):  # d_k = g_{t-k} - g_{t-k-1}
            newer = padded[hist - 1 - k : hist - 1 - k + n_t]
            older = padded[hist - 2 - k : hist - 2 - k + n_t]
            out[:, length * (1 + k) : length * (2 + k)] = newer - older
        if self._pac is not None:
            bank = self._pac
            pac = padded[:, bank.slots]  # (T + hist - 1, n_used)
            win = np.lib.stride_tricks.sliding_window_view(pac, self.tau_h, axis=0)[-n_t:]
            # (T, n_used, tau_h) -> (T, tau_h * n_used), oldest frame first
            flat = np.ascontiguousarray(win.transpose(0, 2, 1)).reshape(n_t, -1)
            reim = flat @ bank.coefs
            _band_amplitudes(reim, bank, out[:, self.full_dim - self.n_bands :])
        return out if self._keep is None else out[:, self._keep]

    def incremental(self, baseline_counts: np.ndarray) -> IncrementalFeatures:
        """A per-frame updater for one finger, grounded with that finger's own baseline."""
        return IncrementalFeatures(self, baseline_counts)


@dataclass
class _Views:
    """Pre-made views into the ring buffers, one set per write position (no per-frame slicing)."""

    row: list[np.ndarray] = field(default_factory=list)
    row_twin: list[np.ndarray] = field(default_factory=list)
    newer: list[np.ndarray] = field(default_factory=list)
    older: list[np.ndarray] = field(default_factory=list)
    pac_row: list[np.ndarray] = field(default_factory=list)
    pac_twin: list[np.ndarray] = field(default_factory=list)
    pac_flat: list[np.ndarray] = field(default_factory=list)


class IncrementalFeatures:
    """Ring buffer of the last tau_H grounded frames; ``update(frame)`` returns the newest features.

    The returned array is an internal buffer, overwritten by the next update (copy it to keep it).
    Nothing is allocated per frame beyond numpy scalars; the vector equals ``FeatureExtractor.batch``
    row t bitwise for the same frame history.
    """

    def __init__(self, extractor: FeatureExtractor, baseline_counts: np.ndarray) -> None:
        self.extractor = extractor
        self._ground = extractor.grounding_vector(baseline_counts)
        length = extractor.frame_len
        self._hist = max(extractor.tau_h, 1 + extractor.n_deltas)
        h = self._hist
        # double-length ring: row i and row i + h hold the same frame, so rows i+1 .. i+h are the
        # window in time order (oldest first) as one contiguous block
        self._ring = np.zeros((2 * h, length))
        self._full = np.zeros(extractor.full_dim)
        self._keep = extractor._keep
        self.out = self._full if self._keep is None else np.zeros(extractor.dim)
        self._grounded = np.zeros(length)
        v = _Views()
        n_d = extractor.n_deltas
        deltas = self._full[length : length * (1 + n_d)].reshape(n_d, length)[::-1] if n_d else None
        for i in range(h):
            v.row.append(self._ring[i])
            v.row_twin.append(self._ring[i + h])
            win = self._ring[i + 1 : i + 1 + h]
            if n_d:
                v.newer.append(win[h - n_d :])
                v.older.append(win[h - n_d - 1 : h - 1])
        self._deltas = deltas
        self._pac = extractor._pac
        if self._pac is not None:
            bank = self._pac
            self._pac_ring = np.zeros((2 * h, bank.n_used))
            for i in range(h):
                v.pac_row.append(self._pac_ring[i])
                v.pac_twin.append(self._pac_ring[i + h])
                v.pac_flat.append(self._pac_ring[i + 1 + h - extractor.tau_h : i + 1 + h].reshape(-1))
            self._reim = np.zeros(bank.coefs.shape[1])
            self._sq = np.zeros(bank.coefs.shape[1])
            self._power = np.zeros(bank.coefs.shape[1] // 2)
            self._bands_out = self._full[extractor.full_dim - extractor.n_bands :]
        self._v = v
        self._raw_out = self._full[:length]
        self._pos = 0
        self._started = False

    def reset(self) -> None:
        """Forget the history: the next frame is treated as the first."""
        self._started = False
        self._pos = 0

    def update(self, frame_counts: np.ndarray) -> np.ndarray:
        """Push one raw frame (L,) counts; returns the (dim,) float64 feature vector (internal buffer)."""
        np.subtract(frame_counts, self._ground, out=self._grounded)
        v = self._v
        if not self._started:
            self._ring[:] = self._grounded
            if self._pac is not None:
                self._pac_ring[:] = self._grounded[self._pac.slots]
            self._started = True
            self._pos = self._hist - 1
        else:
            self._pos = (self._pos + 1) % self._hist
            i = self._pos
            v.row[i][:] = self._grounded
            v.row_twin[i][:] = self._grounded
            if self._pac is not None:
                v.pac_row[i][:] = self._grounded[self._pac.slots]
                v.pac_twin[i][:] = v.pac_row[i]
        i = self._pos
        self._raw_out[:] = self._grounded
        if self._deltas is not None:
            np.subtract(v.newer[i], v.older[i], out=self._deltas)
        if self._pac is not None:
            np.matmul(v.pac_flat[i], self._pac.coefs, out=self._reim)
            _band_amplitudes(self._reim, self._pac, self._bands_out, self._sq, self._power)
        if self._keep is not None:
            np.take(self._full, self._keep, out=self.out)
        return self.out


def shift_for_horizon(
    features: np.ndarray, labels: np.ndarray, tau_f_frames: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pair X[t] with y[t + tau_f] within one trial (the paper's c_{t+tau_f} = f(phi(x_{t-tau_H:t})))."""
    if int(tau_f_frames) != tau_f_frames or tau_f_frames < 0:
        raise FingersMarlError(f"tau_f_frames={tau_f_frames!r} is not allowed; it must be an integer >= 0")
    if features.shape[0] != labels.shape[0]:
        raise FingersMarlError(
            f"features has {features.shape[0]} rows and labels {labels.shape[0]}; "
            "expected the same trial length"
        )
    n_t = features.shape[0] - int(tau_f_frames)
    if n_t <= 0:
        return features[:0], labels[:0]
    return features[:n_t], labels[int(tau_f_frames) : int(tau_f_frames) + n_t]
