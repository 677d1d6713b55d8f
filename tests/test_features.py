"""Slip features: batch and per-frame paths agree bitwise, are causal, and respect the Pac rate."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.features import (
    FEATURE_KINDS,
    PAC_SUB_BANDS_HZ,
    FeatureConfig,
    FeatureExtractor,
    resolve_spec,
    shift_for_horizon,
)
from fingers_marl.errors import FingersMarlError

SENSORS = ("biotac", "biotac_sp")
#: pac_band history long enough to resolve 30..200 Hz on each sensor (about 50 ms)
PAC_TAU_H = {"biotac": 5, "biotac_sp": 50}


def configs(sensor: str) -> list[FeatureConfig]:
    return [
        FeatureConfig("raw"),
        FeatureConfig("raw_delta"),
        FeatureConfig("window", 4),
        FeatureConfig("pac_band", PAC_TAU_H[sensor]),
    ]


def frames_for(sensor: str, n_frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random 12-bit frames with a drifting pressure and a noisy baseline that is not a whole count."""
    rng = np.random.default_rng(seed)
    spec = resolve_spec(sensor)
    base = rng.uniform(1700, 3400, spec.frame_len)
    frames = base + rng.normal(0, 80, (n_frames, spec.frame_len)) + np.linspace(0, 300, n_frames)[:, None]
    return np.clip(np.rint(frames), 0, 4095).astype(np.int16), base + rng.uniform(-0.5, 0.5, spec.frame_len)


@pytest.mark.parametrize("sensor", SENSORS)
def test_incremental_equals_batch_bitwise(sensor: str) -> None:
    frames, base = frames_for(sensor, 180, seed=1)
    for cfg in configs(sensor):
        fx = FeatureExtractor(sensor, cfg)
        batch = fx.batch(frames, base)
        inc = fx.incremental(base)
        rows = np.array([inc.update(f).copy() for f in frames])
        assert rows.shape == batch.shape == (len(frames), fx.dim)
        assert np.array_equal(rows, batch), cfg.kind  # bitwise, not approximately
        # a reset starts a new history: the next trial matches its own batch features
        inc.reset()
        again = np.array([inc.update(f).copy() for f in frames[::-1]])
        assert np.array_equal(again, fx.batch(frames[::-1], base)), cfg.kind


@pytest.mark.parametrize("sensor", SENSORS)
def test_features_are_exact_in_float32(sensor: str) -> None:
    """Multiples of 1/16 count: what lets float32 ONNX forests match scikit-learn exactly."""
    frames, base = frames_for(sensor, 120, seed=2)
    for cfg in configs(sensor):
        x = FeatureExtractor(sensor, cfg).batch(frames, base)
        assert np.array_equal(x.astype(np.float32).astype(np.float64), x)
        assert np.array_equal(np.rint(x * 16) / 16, x)


def test_update_reuses_one_buffer() -> None:
    frames, base = frames_for("biotac_sp", 5, seed=3)
    inc = FeatureExtractor("biotac_sp", FeatureConfig("raw_delta")).incremental(base)
    first = inc.update(frames[0])
    assert all(inc.update(f) is first for f in frames[1:])


@pytest.mark.parametrize("sensor", SENSORS)
def test_layout_dims_and_causal_padding(sensor: str) -> None:
    spec = resolve_spec(sensor)
    frames, base = frames_for(sensor, 60, seed=4)
    length = spec.frame_len
    dims = {c.kind: FeatureExtractor(sensor, c).dim for c in configs(sensor)}
    assert dims == {"raw": length, "raw_delta": 2 * length, "window": 4 * length, "pac_band": 2 * length + 4}
    fx = FeatureExtractor(sensor, FeatureConfig("window", 4))
    x = fx.batch(frames, base)
    g = frames.astype(float) - fx.grounding_vector(base)
    assert np.array_equal(x[:, :length], g)
    assert np.array_equal(x[10, length : 2 * length], g[10] - g[9])
    assert np.array_equal(x[10, 3 * length :], g[8] - g[7])
    assert np.all(x[0, length:] == 0)  # the first frame has no past: deltas are exactly 0
    # causal: changing the future leaves earlier rows alone
    later = frames.copy()
    later[30:] = 4095 - later[30:]
    assert np.array_equal(fx.batch(later, base)[:30], x[:30])
    # window over 2 frames is the paper's raw + delta
    assert np.array_equal(
        FeatureExtractor(sensor, FeatureConfig("window", 2)).batch(frames, base),
        FeatureExtractor(sensor, FeatureConfig("raw_delta")).batch(frames, base),
    )
    # temperatures are not grounded by default (paper: pressure and deformation channels)
    assert fx.grounding_vector(base)[spec.channel_slices["tdc"]] == 0


def pac_sine_frames(sensor: str, freq_hz: float, amplitude_counts: float, n_frames: int) -> np.ndarray:
    """Frames whose Pac slots carry a sine sampled at the sensor's own Pac rate (newest slots last)."""
    spec = resolve_spec(sensor)
    pac = spec.channel_slices["pac"]
    n_slots = pac.stop - pac.start
    frames = np.full((n_frames, spec.frame_len), 2000.0)
    ends = ((np.arange(n_frames) + 1) * spec.pac_rate_hz // spec.frame_rate_hz).astype(int)
    idx = ends[:, None] - n_slots + np.arange(n_slots)[None, :]
    frames[:, pac] = 2040 + amplitude_counts * np.sin(2 * np.pi * freq_hz * idx / spec.pac_rate_hz)
    return np.rint(frames).astype(np.int16)


@pytest.mark.parametrize("sensor", SENSORS)
def test_pac_band_measures_band_rms_at_the_sensor_rate(sensor: str) -> None:
    fx = FeatureExtractor(sensor, FeatureConfig("pac_band", PAC_TAU_H[sensor]))
    base = np.full(fx.frame_len, 2000.0)
    names = fx.names[-4:]
    assert names == ("pac_band_30_60hz", "pac_band_60_100hz", "pac_band_100_200hz", "pac_band_30_200hz")
    for freq, band in ((45.0, 0), (80.0, 1), (150.0, 2)):
        x = fx.batch(pac_sine_frames(sensor, freq, 200.0, 200), base)[-1, -4:]
        rms = 200.0 / np.sqrt(2)
        assert x[3] == pytest.approx(rms, rel=0.2), (freq, x)
        assert x[band] > 0.6 * rms and x[band] == max(x[:3])
    # out of band (600 Hz) gives little (the SP's dropped samples leak some: timing jitter), a
    # constant offset exactly nothing
    assert fx.batch(pac_sine_frames(sensor, 600.0, 200.0, 200), base)[-1, -1] < 0.15 * 200
    flat = pac_sine_frames(sensor, 100.0, 0.0, 50)
    assert np.all(fx.batch(flat, base)[:, -4:] == 0)
    expected_rate = {"biotac": 2200.0, "biotac_sp": 4000.0}[sensor]  # SP: the 4 always-new slots per 1 ms
    assert fx.metadata()["pac_sample_rate_hz"] == expected_rate


def test_config_errors_name_the_argument() -> None:
    with pytest.raises(FingersMarlError, match="kind='spectrum'"):
        FeatureConfig("spectrum")
    with pytest.raises(FingersMarlError, match="tau_h_frames=3"):
        FeatureConfig("raw_delta", 3)
    with pytest.raises(FingersMarlError, match="tau_h_frames=5 is too short.*use tau_h_frames >= "):
        FeatureExtractor("biotac_sp", FeatureConfig("pac_band", 5))
    fx = FeatureExtractor("biotac", FeatureConfig("raw"))
    with pytest.raises(FingersMarlError, match=r"frames_counts has shape \(3, 32\)"):
        fx.batch(np.zeros((3, 32)), np.zeros(44))
    with pytest.raises(FingersMarlError, match="baseline_counts"):
        fx.batch(np.zeros((3, 44)), np.zeros(32))
    assert set(FEATURE_KINDS) == {"raw", "raw_delta", "window", "pac_band"}


def test_shift_for_horizon_pairs_x_t_with_y_t_plus_tau() -> None:
    x = np.arange(10.0)[:, None]
    y = np.arange(10) % 3
    xs, ys = shift_for_horizon(x, y, 3)
    assert xs.shape == (7, 1) and np.array_equal(ys, y[3:]) and np.array_equal(xs[:, 0], x[:7, 0])
    assert shift_for_horizon(x, y, 0)[1].tolist() == y.tolist()
    assert shift_for_horizon(x, y, 12)[0].shape == (0, 1)
    with pytest.raises(FingersMarlError, match="tau_f_frames=-1"):
        shift_for_horizon(x, y, -1)


def test_pac_sub_bands_may_lie_outside_the_whole_band() -> None:
    """A 200..1000 Hz sub-band beside the default ones: the whole-band column is still 30..200 Hz."""
    sensor = "biotac"
    frames, base = frames_for(sensor, 40, seed=9)
    default = FeatureExtractor(sensor, FeatureConfig("pac_band", 5))
    bands = (*PAC_SUB_BANDS_HZ, (200.0, 1000.0))
    wide = FeatureExtractor(sensor, FeatureConfig("pac_band", 5, sub_bands_hz=bands))
    assert wide.dim == default.dim + 1
    a, b = default.batch(frames, base), wide.batch(frames, base)
    assert np.array_equal(a[:, default.band_column], b[:, wide.band_column])
    assert np.array_equal(a[:, -4:-1], b[:, -5:-2])
    # the incremental path agrees with the batch one on the new band too
    inc = wide.incremental(base)
    rows = np.array([inc.update(f).copy() for f in frames])
    assert np.array_equal(rows, b)
