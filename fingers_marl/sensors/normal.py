"""Contact normal from one grounded frame: the N(x_t) of the paper's control law.

Method (model-based template matching): the fingertip surface (the spec's capsule) is sampled
every ~1 mm; for each surface point the electrode kernel of the sensor model (the same Gaussian
of distance, ``ModelParameters.electrode_spread_m``) gives the expected pattern of electrode
drops. The estimate is the score-weighted mean outward normal of the best-matching points
(score = drop pattern . template / |template|). Electrodes alone carry the location; Pdc/Pac are
not used. With no electrode drop above ``NO_CONTACT_DROP_COUNTS`` the pad normal (0, 0, -1) is
returned. Against real sensors the kernel width would be fitted from presses.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors.model import DEFAULT_PARAMETERS, ModelParameters
from fingers_marl.spec.sensors import SensorSpec, get_sensor_spec

#: about 2.5 x the noisiest real rest electrode (12.2 counts std, spec.sensors.REST_STATISTICS)
NO_CONTACT_DROP_COUNTS = 30.0
#: surface sampling step of the template grid (assumption: finer than the 3.5 mm electrode pitch)
GRID_STEP_M = 1.0e-3
#: how many best-matching surface points are averaged
TOP_K = 6


def capsule_surface_grid(spec: SensorSpec, step_m: float = GRID_STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """Points (m) and outward normals on the spec's fingertip capsule (cylinder plus two caps)."""
    tip = spec.tip
    r = tip.radius_m
    n_around = max(8, int(round(2 * np.pi * r / step_m)))
    theta = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    xs = np.arange(tip.x_back_m, tip.x_front_m + step_m / 2, step_m)
    tx, tt = np.meshgrid(xs, theta, indexing="ij")
    cyl_n = np.stack([np.zeros_like(tt), np.cos(tt), np.sin(tt)], axis=-1).reshape(-1, 3)
    cyl_p = cyl_n * r
    cyl_p[:, 0] = tx.ravel()
    caps_p, caps_n = [], []
    n_polar = max(2, int(round(np.pi / 2 * r / step_m)))
    for sign, x0 in ((1.0, tip.x_front_m), (-1.0, tip.x_back_m)):
        for j in range(1, n_polar + 1):
            polar = j * (np.pi / 2) / n_polar  # angle from the cylinder rim toward the pole
            m = max(1, int(round(n_around * np.cos(polar))))
            phi = np.linspace(0, 2 * np.pi, m, endpoint=False)
            nrm = np.stack([np.full(m, sign * np.sin(polar)), np.cos(polar) * np.cos(phi),
                            np.cos(polar) * np.sin(phi)], axis=-1)
            caps_n.append(nrm)
            caps_p.append(nrm * r + np.array([x0, 0.0, 0.0]))
    normals = np.concatenate([cyl_n, *caps_n])
    points = np.concatenate([cyl_p, *caps_p])
    return points, normals


@lru_cache(maxsize=8)
def _templates(name: str, params: ModelParameters) -> tuple[np.ndarray, np.ndarray]:
    spec = get_sensor_spec(name)
    points, normals = capsule_surface_grid(spec)
    e = spec.electrode_positions_m
    d2 = ((points[:, None, :] - e[None, :, :]) ** 2).sum(-1) - params.skin_thickness_m**2
    t = np.exp(-d2 / (2 * params.electrode_spread_m**2))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, normals


class ContactNormalEstimator:
    """The estimate for one sensor, one grounded frame at a time (the control law's per-frame call).

    Templates, channel slice and scratch buffers are made once here, so a frame costs the template
    scores, the top-k selection and a few float operations; the result equals
    :func:`estimate_contact_normal`'s bit for bit: the scores, the selection and the weighted mean are
    the same numpy calls on the same numbers. Only the checks are cheaper, on floats, with the same
    outcome: the frame's sum is finite unless a value is NaN or inf (or the sum overflows: then the
    full check runs), and the largest drop is below the contact threshold exactly when the negated
    smallest electrode value is.
    """

    def __init__(self, spec: SensorSpec | str, params: ModelParameters = DEFAULT_PARAMETERS) -> None:
        self.spec = get_sensor_spec(spec) if isinstance(spec, str) else spec
        self._templates, self._normals = _templates(self.spec.name, params)
        self._electrodes = self.spec.channel_slices["electrodes"]
        self._drop = np.zeros(self._electrodes.stop - self._electrodes.start)
        self._scores = np.zeros(self._templates.shape[0])
        self._top_normals = np.zeros((TOP_K, 3))

    def estimate(self, grounded_frame: np.ndarray) -> tuple[float, float, float]:
        """Outward contact normal (unit, tip frame) of one grounded frame (frame_len,) float64."""
        values = grounded_frame.tolist()  # the checks on floats: a numpy reduction costs more
        if not math.isfinite(sum(values)) and not np.isfinite(grounded_frame).all():
            raise FingersMarlError("grounded_frame holds NaN or inf")
        if -min(values[self._electrodes]) < NO_CONTACT_DROP_COUNTS:  # max(max(-e, 0)) below it
            return PAD_NORMAL_TIP
        drop = np.negative(grounded_frame[self._electrodes], out=self._drop)
        np.maximum(drop, 0.0, out=drop)
        return _normal_of_drop(drop, self._templates, self._normals, self._scores, self._top_normals)


def estimate_contact_normal(grounded_frame: np.ndarray, spec: SensorSpec | str,
                            params: ModelParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """Outward contact normal (unit, tip frame) from grounded frame(s).

    ``grounded_frame`` has shape (frame_len,) -> returns (3,), or (n, frame_len) -> (n, 3).
    """
    spec = get_sensor_spec(spec) if isinstance(spec, str) else spec
    g = np.asarray(grounded_frame, dtype=float)
    if g.shape[-1:] != (spec.frame_len,) or g.ndim not in (1, 2):
        raise FingersMarlError(f"grounded_frame has shape {g.shape}; expected ({spec.frame_len},) or "
                               f"(n, {spec.frame_len}) for {spec.name}")
    if not np.isfinite(g).all():
        raise FingersMarlError("grounded_frame holds NaN or inf")
    templates, normals = _templates(spec.name, params)
    if g.ndim == 1:
        drop = np.maximum(-g[spec.channel_slices["electrodes"]], 0.0)
        if drop.max() < NO_CONTACT_DROP_COUNTS:
            return np.array(PAD_NORMAL_TIP)
        return np.array(_normal_of_drop(drop, templates, normals))
    drop = np.maximum(-g[:, spec.channel_slices["electrodes"]], 0.0)
    scores = drop @ templates.T  # (n, n_points)
    top = np.argpartition(-scores, TOP_K, axis=1)[:, :TOP_K]
    w = np.take_along_axis(scores, top, axis=1)
    est = (normals[top] * w[..., None]).sum(axis=1)
    norm = np.linalg.norm(est, axis=1, keepdims=True)
    no_signal = (drop.max(axis=1) < NO_CONTACT_DROP_COUNTS) | (norm[:, 0] <= 0)
    return np.where(no_signal[:, None], np.array(PAD_NORMAL_TIP), est / np.where(norm > 0, norm, 1.0))


def _normal_of_drop(drop: np.ndarray, templates: np.ndarray, normals: np.ndarray,
                    scores: np.ndarray | None = None,
                    top_normals: np.ndarray | None = None) -> tuple[float, float, float]:
    """One frame's estimate from its electrode drops (a contact: the largest at least
    ``NO_CONTACT_DROP_COUNTS``); ``scores`` (n_points,) and ``top_normals`` (TOP_K, 3) optional
    scratch. ndarray methods, not numpy's functions: the same calls without a wrapper each."""
    scores = np.matmul(templates, drop, out=scores)
    top = scores.argpartition(-TOP_K)[-TOP_K:]
    return _unit(scores[top] @ normals.take(top, axis=0, out=top_normals))


def _unit(est: np.ndarray) -> tuple[float, float, float]:
    """``est`` (3,) scaled to unit length, or the pad normal if it has none."""
    norm = math.sqrt(est @ est)
    if not norm > 0:
        return PAD_NORMAL_TIP
    x, y, z = est.tolist()
    return x / norm, y / norm, z / norm
