"""A small real-like recording for tests, docs and the benchmark: NOT a real slip recording.

No real slip recording ships (or is on the test machines). This writes a CSV in the import format
(docs/real_data.md) that is as close to one as the shipped data allows: one live BioTac SP of the
shipped rest recording (``fingers_marl/data/biotacsp_rest_5sensors.csv``) gives the electrode rest
levels and the real noise (its recorded frames about their mean, resampled to the chosen rate); a
contact lowers the electrodes under it (a Gaussian bump over the electrode layout, depth and
width assumptions); a stable grasp wobbles slowly, a slipping one moves the contact over the skin
and loses depth after a random onset. Electrodes only, every sequence starting in contact, one
label per sequence, as in the public recording of issue 20. The contact script is its own (not the
sensor model's), so a simulated-data predictor is not graded on its own simulator.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fingers_marl.spec.sensors import COUNT_MAX, COUNT_MIN, get_sensor_spec, load_real_rest_frames

#: eleven household objects, as in the public recording (names only)
HOUSEHOLD_OBJECTS: tuple[str, ...] = ("bottle", "box", "can", "cup", "mug", "sponge", "ball", "jar",
                                      "tube", "spray", "glass")
#: the shipped recording's frame rate, Hz (docs/sources.md, "Shipped data files")
REST_RECORDING_RATE_HZ = 100.0


@dataclass(frozen=True)
class RealLikeConfig:
    """Shape of the real-like sequences (assumptions, chosen to give the real figures of
    docs/sources.md section 2 within a factor of 1.5)."""

    rate_hz: float = 93.0
    objects: tuple[str, ...] = HOUSEHOLD_OBJECTS
    stable_per_object: int = 2
    slip_per_object: int = 2
    duration_s: tuple[float, float] = (1.2, 2.2)
    depth_counts: tuple[float, float] = (200.0, 700.0)  # electrode drop under the contact's centre
    width_m: float = 4.0e-3  # the bump's standard deviation over the skin
    wobble: tuple[float, float] = (0.01, 0.04)  # relative depth wobble while holding
    wobble_hz: tuple[float, float] = (0.3, 2.0)
    slip_onset: tuple[float, float] = (0.0, 0.5)  # fraction of the sequence
    slip_speed_mps: tuple[float, float] = (0.002, 0.006)  # the contact's drift over the skin
    slip_depth_loss: tuple[float, float] = (0.1, 0.4)
    sensor_index: int = 1  # which live sensor of the shipped recording


def _sequence(cfg: RealLikeConfig, rng: np.random.Generator, rest: np.ndarray, slipping: bool) -> np.ndarray:
    """(T, 24) electrode counts of one sequence."""
    spec = get_sensor_spec("biotac_sp")
    pos = spec.electrode_positions_m
    n_t = int(rng.uniform(*cfg.duration_s) * cfg.rate_hz)
    t = np.arange(n_t) / cfg.rate_hz
    centre = pos[rng.integers(pos.shape[0])] + rng.normal(0.0, 1.5e-3, 3)
    heading = rng.normal(size=3)
    heading /= np.linalg.norm(heading)
    depth = rng.uniform(*cfg.depth_counts) * np.ones(n_t)
    moved = np.zeros(n_t)
    if slipping:
        onset = rng.uniform(*cfg.slip_onset) * t[-1]
        since = np.maximum(t - onset, 0.0)
        moved = rng.uniform(*cfg.slip_speed_mps) * since
        depth *= 1.0 - rng.uniform(*cfg.slip_depth_loss) * since / max(t[-1] - onset, 1e-9)
    else:
        depth *= 1.0 + rng.uniform(*cfg.wobble) * np.sin(2 * np.pi * rng.uniform(*cfg.wobble_hz) * t
                                                          + rng.uniform(0, 2 * np.pi))
    c = centre[None, :] + moved[:, None] * heading[None, :]
    dist2 = ((pos[None, :, :] - c[:, None, :]) ** 2).sum(axis=2)
    bump = np.exp(-dist2 / (2 * cfg.width_m**2))
    noise = _recorded_noise(rest, rng, t)
    return rest.mean(axis=0)[None, :] - depth[:, None] * bump + noise


def _recorded_noise(rest: np.ndarray, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """The recorded frames about their mean, nearest to the times ``t`` from a random start."""
    start = rng.integers(rest.shape[0])
    idx = (start + np.rint(t * REST_RECORDING_RATE_HZ).astype(int)) % rest.shape[0]
    return rest[idx] - rest.mean(axis=0)[None, :]


def write_real_like_recording(path: str | Path, rng: np.random.Generator,
                              config: RealLikeConfig = RealLikeConfig(), *,
                              rest_path: str | Path | None = None) -> Path:
    """Write the recording CSV (columns sequence, object, label, e1..e24); with ``rest_path`` also
    the sensor's rest recording in the same format (its shipped frames at the chosen rate)."""
    rest = load_real_rest_frames()["electrodes"][:, config.sensor_index]
    names = [f"e{i + 1}" for i in range(rest.shape[1])]
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sequence", "object", "label", *names])
        n = 0
        for obj in config.objects:
            for slipping in [False] * config.stable_per_object + [True] * config.slip_per_object:
                seq = _sequence(config, rng, rest, slipping)
                counts = np.clip(np.rint(seq), COUNT_MIN, COUNT_MAX).astype(int)
                for row in counts:
                    w.writerow([f"s{n:03d}", obj, "slip" if slipping else "stable", *row.tolist()])
                n += 1
    if rest_path is not None:
        t = np.arange(int(rest.shape[0] / REST_RECORDING_RATE_HZ * config.rate_hz)) / config.rate_hz
        idx = np.minimum(np.rint(t * REST_RECORDING_RATE_HZ).astype(int), rest.shape[0] - 1)
        with open(rest_path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            w.writerows(np.rint(rest[idx]).astype(int).tolist())
    return path
