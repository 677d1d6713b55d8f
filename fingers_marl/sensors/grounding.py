"""Grounding (taring): per-channel baselines from rest frames, subtracted explicitly.

The paper grounds every pressure and deformation channel before training "preventing parametric
differences in the sensors (for example nominal fluid pressure) from correlating to slip"; two
simulated sensors never share rest values either. A Grounding is fitted from frames taken with
no contact, applied to later frames, and stored (``to_dict``) with a dataset or a model so the
same offsets can be reproduced. All Pac slots of a frame share one baseline (one channel).

Grounded values are ``counts - baseline`` as float64: Pdc and Pac rise with pressure, electrodes
fall (negative) near a contact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.sensors import CHANNELS, SensorSpec, get_sensor_spec


class Grounding:
    """Baselines of ``n_sensors`` sensors of one spec, accumulated from rest frames."""

    def __init__(self, spec: SensorSpec | str, n_sensors: int) -> None:
        self.spec = get_sensor_spec(spec) if isinstance(spec, str) else spec
        if not isinstance(n_sensors, int | np.integer) or n_sensors < 1:
            raise FingersMarlError(f"n_sensors={n_sensors!r} is not allowed; it must be an integer >= 1")
        self.n_sensors = int(n_sensors)
        self._sums = np.zeros((self.n_sensors, self.spec.frame_len))
        self._n_frames = 0

    @classmethod
    def fit(cls, spec: SensorSpec | str, rest_frames: np.ndarray) -> Grounding:
        """A Grounding from rest frames of shape (n_frames, n_sensors, frame_len)."""
        rest_frames = np.asarray(rest_frames)
        if rest_frames.ndim != 3:
            raise FingersMarlError(f"rest_frames has shape {rest_frames.shape}; expected "
                                   "(n_frames, n_sensors, frame_len)")
        g = cls(spec, rest_frames.shape[1])
        g.add_rest(rest_frames)
        return g

    @property
    def n_rest_frames(self) -> int:
        return self._n_frames

    @property
    def fitted(self) -> bool:
        return self._n_frames > 0

    def _check(self, frames: np.ndarray, argument: str) -> np.ndarray:
        frames = np.asarray(frames)
        shape = (self.n_sensors, self.spec.frame_len)
        if frames.ndim == 1 and self.n_sensors == 1:
            frames = frames[None, :]
        if frames.ndim < 2 or frames.shape[-2:] != shape:
            raise FingersMarlError(f"{argument} has shape {frames.shape}; its last two axes must be "
                                   f"(n_sensors, frame_len) = {shape} for {self.spec.name}")
        if not np.isfinite(frames).all():
            raise FingersMarlError(f"{argument} holds NaN or inf")
        return frames

    def add_rest(self, frames: np.ndarray) -> None:
        """Accumulate frames taken at rest, shape (..., n_sensors, frame_len)."""
        frames = self._check(frames, "rest frames").reshape(-1, self.n_sensors, self.spec.frame_len)
        self._sums += frames.sum(axis=0, dtype=float)
        self._n_frames += frames.shape[0]

    @property
    def baseline_counts(self) -> np.ndarray:
        """Baseline of every frame index, shape (n_sensors, frame_len); Pac slots share one."""
        if not self.fitted:
            raise FingersMarlError("this Grounding has no rest frames yet; call add_rest() (or "
                                   "Grounding.fit) with frames taken at rest before grounding")
        mean = self._sums / self._n_frames
        pac = self.spec.channel_slices["pac"]
        mean[:, pac] = mean[:, pac].mean(axis=1, keepdims=True)
        return mean

    def apply(self, frames: np.ndarray) -> np.ndarray:
        """Grounded values (float64) of frames shaped (..., n_sensors, frame_len)."""
        baseline = self.baseline_counts
        return self._check(frames, "frames").astype(float) - baseline

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data: the spec name, the count of rest frames, baselines per channel."""
        base = self.baseline_counts
        sl = self.spec.channel_slices
        return {
            "sensor": self.spec.name,
            "n_sensors": self.n_sensors,
            "n_rest_frames": self._n_frames,
            "baselines": {ch: base[:, sl[ch]].tolist() for ch in CHANNELS},
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Grounding:
        """The Grounding that ``to_dict`` described."""
        try:
            g = cls(data["sensor"], int(data["n_sensors"]))
            n = int(data["n_rest_frames"])
            sl = g.spec.channel_slices
            base = np.zeros((g.n_sensors, g.spec.frame_len))
            for ch in CHANNELS:
                base[:, sl[ch]] = np.asarray(data["baselines"][ch], dtype=float)
        except (KeyError, TypeError, ValueError) as err:
            raise FingersMarlError(f"data is not a Grounding.to_dict() result: {err!r}") from err
        if n < 1:
            raise FingersMarlError(f"n_rest_frames={n!r} is not allowed; it must be >= 1")
        g._sums = base * n
        g._n_frames = n
        return g
