"""Simulated grasp sequences shaped like a real recording, to train a predictor for a real sensor.

A real recording of slip and stable grasps (docs/real_data.md) starts every sequence already in
contact, carries one label per sequence, has some channels only (often the electrodes) and its own
frame rate (about 93 Hz for the public BioTac SP one). A predictor trained on the simulator's
collection (1 kHz, every channel, grounded on rest) calls every frame of it "no contact". This
module runs the sensor model (:class:`~fingers_marl.sensors.model.BioTacArray`) on scripted grasps
and hands over sequences the way the real ones come: recorded after the press has settled, sampled
at the real rate, the absent channels zeroed, grounded on their first frames, one label each.

Matched to the real figures (docs/sources.md section 2, "A real slip recording"): electrode rest
levels with the pattern real sensors share; frame-to-frame noise at the real rate; the largest
change from a sequence's first frame (a few tens of counts when it holds, a few hundred when it
slips). Domain randomisation (``randomise``) gives each simulated sensor its own electrode gain,
offset and extra noise, so the predictor does not learn one sensor's scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.features import ALL_CHANNELS, FeatureConfig, resolve_spec
from fingers_marl.agents.predictors import SlipPredictor, train_slip_predictor
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.evaluation.datasets import DatasetWriter, Trial, TrialMeta
from fingers_marl.evaluation.labels import CONTACT, SLIP
from fingers_marl.evaluation.real_data import DEFAULT_BASELINE_FRAMES, first_frames_grounding
from fingers_marl.sensors.materials import MATERIALS
from fingers_marl.sensors.model import DEFAULT_PARAMETERS, BioTacArray, ModelParameters
from fingers_marl.sensors.scripted import STEP_S, make_contact, surface_point
from fingers_marl.spec.sensors import COUNT_MAX, COUNT_MIN

#: docs/sources.md section 2 (a real slip recording, BioTac SP at 93 Hz): the electrodes' mean
#: absolute frame-to-frame change in stable contact
REAL_FRAME_NOISE_COUNTS = 3.4
#: the press reaches its force over this, at the start of settling (assumption, as scripted.press)
PRESS_RAMP_S = 0.05
#: friction coefficient of the scripted grasps (assumption: the objects' 0.45..0.8, docs/sources.md)
GRASP_FRICTION = 0.5
#: E|x_t - x_{t-1}| of white noise of unit standard deviation: sqrt(2) sqrt(2 / pi)
_MEAN_ABS_DIFF_PER_STD = 2.0 / math.sqrt(math.pi)


def matched_noise_scale(params: ModelParameters = DEFAULT_PARAMETERS, sensor: str = "biotac_sp") -> float:
    """The electrode noise scale that gives the real frame-to-frame noise at the middle of the
    model's per-sensor noise range (geometric mean of the rest recording's medians)."""
    rest = resolve_spec(sensor).rest.electrode_noise_median_std
    mid = math.sqrt(rest.low * rest.high)
    return REAL_FRAME_NOISE_COUNTS / (_MEAN_ABS_DIFF_PER_STD * mid)


@dataclass(frozen=True)
class SimToRealConfig:
    """What to simulate. Ranges are (low, high), drawn uniformly per sequence.

    The grasp script (assumptions, calibrated so the sequences' statistics match the real ones
    within a factor of 1.5, ``benchmarks/real_data.py``): a press of ``force_n`` settles for
    ``settle_s`` before recording starts; a stable grasp then holds with a slow wobble of the normal
    force; a slipping one lets the tangential load reach the friction limit at a random onset, then
    slides, the grip force dropping and the contact drifting over the skin.
    """

    sensor: str = "biotac_sp"
    frame_rate_hz: float = 93.0
    channels: tuple[str, ...] = ("electrodes",)
    sequences_per_class: int = 60
    batch: int = 20  # sensors simulated side by side
    duration_s: tuple[float, float] = (1.5, 3.0)
    settle_s: float = 0.3
    force_n: tuple[float, float] = (0.5, 3.0)
    holding_load: tuple[float, float] = (0.2, 0.6)  # tangential load / friction limit while it holds
    wobble: tuple[float, float] = (0.04, 0.15)  # relative normal-force wobble while it holds (a hand)
    wobble_hz: tuple[float, float] = (0.3, 2.0)
    slip_onset: tuple[float, float] = (0.0, 0.5)  # fraction of the sequence before the slip
    slip_speed_mps: tuple[float, float] = (0.005, 0.03)
    slip_force_drop: tuple[float, float] = (0.1, 0.5)  # relative drop of the grip force over the slip
    slip_drift_m: tuple[float, float] = (1.0e-3, 4.0e-3)  # contact drift over the skin over the slip
    randomise: bool = True
    gain: tuple[float, float] = (0.8, 1.25)  # electrode change about rest, per simulated sensor
    offset_counts: tuple[float, float] = (-150.0, 150.0)  # added to every electrode, per sensor
    extra_noise_counts: tuple[float, float] = (0.0, 2.0)  # white noise std added, per sensor
    baseline_frames: int = DEFAULT_BASELINE_FRAMES
    seed: int = 0

    def __post_init__(self) -> None:
        check_positive("frame_rate_hz", self.frame_rate_hz)
        check_positive("sequences_per_class", self.sequences_per_class)
        check_positive("batch", self.batch)
        spec = resolve_spec(self.sensor)
        if self.frame_rate_hz > spec.frame_rate_hz:
            raise FingersMarlError(
                f"frame_rate_hz={self.frame_rate_hz:g} is not allowed for sensor {spec.name!r}: the model "
                f"makes frames at {spec.frame_rate_hz} Hz, so at most that"
            )
        for ch in self.channels:
            if ch not in ALL_CHANNELS:
                raise FingersMarlError(f"channels contains {ch!r}; allowed: {list(ALL_CHANNELS)}")

    def model_parameters(self) -> ModelParameters:
        """The sensor model for a real sensor: shared-pattern rest levels (BioTac SP), real noise."""
        rest = "shared_pattern" if resolve_spec(self.sensor).name == "biotac_sp" else "independent"
        return replace(DEFAULT_PARAMETERS, electrode_rest=rest,
                       electrode_noise_scale=matched_noise_scale(DEFAULT_PARAMETERS, self.sensor))


def simulate_sequences(config: SimToRealConfig = SimToRealConfig()) -> list[Trial]:
    """``sequences_per_class`` stable and as many slipping sequences, shaped like the real ones."""
    rng = np.random.default_rng(config.seed)
    out: list[Trial] = []
    materials = sorted(MATERIALS)
    n_total = 2 * config.sequences_per_class
    for start in range(0, n_total, config.batch):
        n = min(config.batch, n_total - start)
        slips = (np.arange(start, start + n) % 2).astype(bool)
        material = materials[(start // config.batch) % len(materials)]
        out += _simulate_batch(config, rng, slips, material, start)
    return out


def _draw(rng: np.random.Generator, bounds: tuple[float, float], n: int) -> np.ndarray:
    return rng.uniform(bounds[0], bounds[1], n)


def _simulate_batch(config: SimToRealConfig, rng: np.random.Generator, slips: np.ndarray,
                    material: str, first_index: int) -> list[Trial]:
    """One BioTacArray of len(slips) sensors through their scripts; sequences at the real rate."""
    spec = resolve_spec(config.sensor)
    n = int(slips.size)
    sensor = BioTacArray(spec, n, rng.spawn(1)[0], material=material, params=config.model_parameters())
    script = _Script.draw(config, rng, spec, slips)
    frames = []
    for k in range(script.n_steps):
        frame = sensor.step(script.contact(k * STEP_S - config.settle_s), STEP_S)
        if frame is not None:
            frames.append(frame)
    stream = np.stack(frames)  # (n_frames, n, frame_len) at the model's frame rate
    rest = sensor.rest_counts
    trials = []
    for i in range(n):
        seq = _resample(stream[:, i], spec.frame_rate_hz, config.frame_rate_hz, config.settle_s,
                        script.duration_s[i])
        seq = _randomise(seq, rest[i], spec, config, rng) if config.randomise else seq
        trials.append(_trial(config, spec, seq, bool(slips[i]), material, first_index + i))
    return trials


@dataclass
class _Script:
    """Per-sensor grasp parameters; ``contact(t)`` the contact state at t seconds after recording starts."""

    duration_s: np.ndarray
    force: np.ndarray
    location: np.ndarray
    normal: np.ndarray
    direction: np.ndarray
    hold: np.ndarray
    wobble: np.ndarray
    wobble_hz: np.ndarray
    phase: np.ndarray
    slips: np.ndarray
    onset_s: np.ndarray
    speed: np.ndarray
    drop: np.ndarray
    drift_mps: np.ndarray
    mu: float
    settle_s: float
    n_steps: int

    @staticmethod
    def draw(config: SimToRealConfig, rng: np.random.Generator, spec: Any, slips: np.ndarray) -> _Script:
        n = slips.size
        duration = _draw(rng, config.duration_s, n)
        tip = spec.tip
        x = rng.uniform(tip.x_back_m + 3e-3, tip.x_front_m - 3e-3, n)
        angle = rng.uniform(-0.5, 0.5, n)
        points = [surface_point(spec, float(x[i]), float(angle[i])) for i in range(n)]
        location = np.array([p for p, _ in points])
        normal = np.array([q for _, q in points])
        heading = rng.uniform(0.0, 2 * np.pi, n)  # slide direction in the surface's tangent plane
        axial = np.tile([1.0, 0.0, 0.0], (n, 1))
        side = np.cross(normal, axial)
        side /= np.linalg.norm(side, axis=1, keepdims=True)
        direction = np.cos(heading)[:, None] * axial + np.sin(heading)[:, None] * side
        onset = _draw(rng, config.slip_onset, n) * duration
        slide_s = np.maximum(duration - onset, STEP_S)
        return _Script(
            duration, _draw(rng, config.force_n, n), location, normal, direction,
            _draw(rng, config.holding_load, n), _draw(rng, config.wobble, n), _draw(rng, config.wobble_hz, n),
            rng.uniform(0.0, 2 * np.pi, n), slips, onset, _draw(rng, config.slip_speed_mps, n),
            _draw(rng, config.slip_force_drop, n), _draw(rng, config.slip_drift_m, n) / slide_s,
            GRASP_FRICTION, config.settle_s, int(round((config.settle_s + duration.max()) / STEP_S)) + 1,
        )

    def contact(self, t_s: float) -> Any:
        """Holding (the press ramps in over the first 50 ms of settling) or, past onset, slipping."""
        ramp = min(max((t_s + self.settle_s) / PRESS_RAMP_S, 0.0), 1.0)
        sliding = self.slips & (t_s >= self.onset_s)
        since = np.where(sliding, t_s - self.onset_s, 0.0)
        slide_s = np.maximum(self.duration_s - self.onset_s, STEP_S)
        wobble = 1.0 + self.wobble * np.sin(2 * np.pi * self.wobble_hz * max(t_s, 0.0) + self.phase)
        letting_go = 1.0 - self.drop * np.minimum(since / slide_s, 1.0)
        force = self.force * ramp * np.where(sliding, letting_go, wobble)
        load = np.where(sliding, 1.0, self.hold)
        location = self.location + (self.drift_mps * since)[:, None] * self.direction
        ft = (load * self.mu * force)[:, None] * self.direction
        velocity = np.where(sliding[:, None], -self.speed[:, None] * self.direction, 0.0)
        return make_contact(force, location, self.normal, ft, velocity, self.mu)


def _resample(stream: np.ndarray, model_rate_hz: float, rate_hz: float, settle_s: float,
              duration_s: float) -> np.ndarray:
    """The model's frames nearest to the real frame times, from the end of settling on."""
    n_out = max(1, int(duration_s * rate_hz))
    times = settle_s + np.arange(n_out) / rate_hz
    idx = np.minimum(np.rint(times * model_rate_hz).astype(int), stream.shape[0] - 1)
    return stream[idx].astype(np.float64)


def _randomise(seq: np.ndarray, rest: np.ndarray, spec: Any, config: SimToRealConfig,
               rng: np.random.Generator) -> np.ndarray:
    """One simulated sensor's own electrode gain about rest, offset and extra noise."""
    sl = spec.channel_slices["electrodes"]
    gain = rng.uniform(*config.gain)
    offset = rng.uniform(*config.offset_counts)
    extra = rng.uniform(*config.extra_noise_counts)
    out = seq.copy()
    el = out[:, sl]
    out[:, sl] = rest[sl] + offset + gain * (el - rest[sl]) + rng.normal(0.0, extra, el.shape)
    return out


def _trial(config: SimToRealConfig, spec: Any, seq: np.ndarray, slipping: bool, material: str,
           index: int) -> Trial:
    """A sequence as an imported one: absent channels zeroed, grounded on its first frames."""
    counts = np.zeros(seq.shape)
    for ch in config.channels:
        sl = spec.channel_slices[ch]
        counts[:, sl] = seq[:, sl]
    counts = np.clip(np.rint(counts), COUNT_MIN, COUNT_MAX).astype(np.int16)
    n_t = counts.shape[0]
    label = SLIP if slipping else CONTACT
    meta = TrialMeta(hand="sim_to_real", sensor=str(spec.name), finger="unknown",
                     object_name=f"sim_{material}",
                     frame_rate_hz=float(config.frame_rate_hz), source="sim_to_real",
                     trial_id=f"sim_{index:05d}")
    return Trial(meta, counts, counts[: config.baseline_frames].mean(axis=0),
                 np.full(n_t, label, dtype=np.int8), np.full(n_t, int(slipping), dtype=np.int8),
                 np.full((n_t, 3), np.nan))


def write_sequences(path: str | Path, config: SimToRealConfig = SimToRealConfig()) -> Path:
    """Simulate and write the sequences as a dataset file, described as an import would be."""
    path = Path(path)
    trials = simulate_sequences(config)
    with DatasetWriter(path, hand="sim_to_real", sensor=config.sensor, channels=config.channels,
                       frame_rate_hz=config.frame_rate_hz,
                       grounding=first_frames_grounding(config.baseline_frames),
                       label_kind="per_sequence") as writer:
        for trial in trials:
            writer.append(trial)
    return path


#: the sim-to-real predictor's default features: the newest grounded frame and 4 deltas (about
#: 50 ms at 93 Hz); on the real-like file raw_delta, window 5 and window 10 scored alike (0.75)
SIM_TO_REAL_FEATURES = FeatureConfig("window", 5)


def train_sim_to_real(out_path: str | Path | None, config: SimToRealConfig = SimToRealConfig(), *,
                      features: FeatureConfig = SIM_TO_REAL_FEATURES, tau_f_frames: int = 0,
                      classifier: str = "random_forest",
                      classifier_params: dict[str, Any] | None = None) -> SlipPredictor:
    """A predictor for a real sensor from simulated sequences only (``simulate_sequences``): its
    features use ``config.channels`` at ``config.frame_rate_hz``; saved to ``out_path`` if given."""
    trials = simulate_sequences(config)
    features = replace(features, channels=tuple(config.channels), frame_rate_hz=float(config.frame_rate_hz))
    predictor = train_slip_predictor(
        trials, config.sensor, features=features, tau_f_frames=tau_f_frames, classifier=classifier,
        classifier_params=classifier_params, seed=config.seed,
        extra={"sim_to_real": _jsonable_config(config),
               "expects_grounding": first_frames_grounding(config.baseline_frames)},
    )
    if out_path is not None:
        predictor.save(out_path)
    return predictor


def _jsonable_config(config: SimToRealConfig) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in config.__dict__.items()}
