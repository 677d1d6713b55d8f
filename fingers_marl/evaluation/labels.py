"""The paper's automatic per-frame labels, and how well they agree with the simulator's true slip.

Veiga & Peters (Tactile Training Data): the object is fixed, so a finger that is in contact
(grounded Pdc above ``T_contact``) and moving (fingertip displacement above a minimum deviation
``dx`` that allows for skin deformation) is slipping. Integer codes, used everywhere in fingers-marl:

=====  ============  ==========================================================
code   name          meaning
=====  ============  ==========================================================
0      NO_CONTACT    grounded Pdc <= T_contact
1      CONTACT       in contact, fingertip moved <= dx during the frame
2      SLIP          in contact, fingertip moved > dx during the frame
=====  ============  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fingers_marl.constants import CONTACT, CONTACT_THRESHOLD_COUNTS, NO_CONTACT, SLIP
from fingers_marl.errors import FingersMarlError, check_positive

#: label code -> name, in code order (the column order of every ``predict_proba``)
LABEL_NAMES: tuple[str, ...] = ("no_contact", "contact", "slip")
N_CLASSES: int = len(LABEL_NAMES)

#: docs/sources.md section 3: slip if the fingertip moved more than about 0.05 mm in one 10 ms frame.
DEFAULT_SLIP_DISPLACEMENT_M: float = 0.05e-3
#: the frame period the displacement threshold above was stated for (BioTac, 100 Hz).
REFERENCE_FRAME_PERIOD_S: float = 0.010


@dataclass(frozen=True)
class LabelConfig:
    """Thresholds of the automatic labels.

    ``slip_displacement_m`` is per ``REFERENCE_FRAME_PERIOD_S``: at another frame period (the 1 kHz
    BioTac SP) the per-frame threshold is scaled by the period ratio, so the same fingertip speed
    (0.05 mm / 10 ms = 5 mm/s) separates slip from contact on both sensors.
    """

    contact_threshold_counts: float = CONTACT_THRESHOLD_COUNTS
    slip_displacement_m: float = DEFAULT_SLIP_DISPLACEMENT_M

    def __post_init__(self) -> None:
        check_positive("contact_threshold_counts", self.contact_threshold_counts, allow_zero=True)
        check_positive("slip_displacement_m", self.slip_displacement_m)

    def displacement_per_frame_m(self, frame_period_s: float) -> float:
        """The slip threshold for one frame of ``frame_period_s``."""
        check_positive("frame_period_s", frame_period_s)
        return self.slip_displacement_m * frame_period_s / REFERENCE_FRAME_PERIOD_S


def automatic_labels(
    pdc_grounded_counts: np.ndarray,
    fingertip_pos_m: np.ndarray,
    frame_period_s: float,
    config: LabelConfig | None = None,
) -> np.ndarray:
    """Label every frame NO_CONTACT / CONTACT / SLIP from grounded Pdc and fingertip motion.

    ``pdc_grounded_counts``: (T,) Pdc minus its rest baseline, counts. ``fingertip_pos_m``: (T, 3)
    fingertip position per frame, m (any fixed frame: only differences are used). The displacement of
    frame t is |p[t] - p[t-1]| (0 for the first frame, which has no predecessor). Returns (T,) int8.
    """
    config = config or LabelConfig()
    pdc = np.asarray(pdc_grounded_counts, dtype=np.float64)
    pos = np.asarray(fingertip_pos_m, dtype=np.float64)
    if pdc.ndim != 1:
        raise FingersMarlError(f"pdc_grounded_counts has shape {pdc.shape}; expected (T,)")
    if pos.shape != (pdc.shape[0], 3):
        raise FingersMarlError(
            f"fingertip_pos_m has shape {pos.shape}; expected ({pdc.shape[0]}, 3) "
            "to match pdc_grounded_counts"
        )
    step_m = np.zeros(pdc.shape[0])
    if pdc.shape[0] > 1:
        step_m[1:] = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    in_contact = pdc > config.contact_threshold_counts
    moving = step_m > config.displacement_per_frame_m(frame_period_s)
    labels = np.full(pdc.shape[0], NO_CONTACT, dtype=np.int8)
    labels[in_contact] = CONTACT
    labels[in_contact & moving] = SLIP
    return labels


@dataclass(frozen=True)
class LabelAgreement:
    """Automatic slip label against the simulator's true slip, over frames with a known truth."""

    n_frames: int
    agreement: float  # fraction of frames where (auto == SLIP) equals true slip
    precision: float  # of the frames labelled SLIP, the fraction truly slipping
    recall: float  # of the truly slipping frames, the fraction labelled SLIP
    n_true_slip: int
    n_auto_slip: int

    def to_dict(self) -> dict[str, float | int]:
        return {
            "n_frames": self.n_frames,
            "agreement": self.agreement,
            "precision": self.precision,
            "recall": self.recall,
            "n_true_slip": self.n_true_slip,
            "n_auto_slip": self.n_auto_slip,
        }


def label_agreement(auto: np.ndarray, true_slip: np.ndarray) -> LabelAgreement:
    """How well the automatic SLIP label matches true slip (the paper could not measure this).

    ``auto``: (T,) label codes; ``true_slip``: (T,) bool, or int8 with -1 for "unknown" (e.g. real
    recordings), whose frames are left out. Precision / recall are NaN when undefined (no frame
    labelled / truly slipping).
    """
    auto = np.asarray(auto)
    truth = np.asarray(true_slip)
    if auto.shape != truth.shape or auto.ndim != 1:
        raise FingersMarlError(
            f"auto has shape {auto.shape} and true_slip {truth.shape}; expected equal (T,)"
        )
    known = truth >= 0 if truth.dtype != np.bool_ else np.ones(truth.shape, dtype=bool)
    pred = auto[known] == SLIP
    real = truth[known].astype(bool)
    n = int(pred.size)
    tp = int(np.sum(pred & real))
    n_pred = int(np.sum(pred))
    n_real = int(np.sum(real))
    return LabelAgreement(
        n_frames=n,
        agreement=float(np.mean(pred == real)) if n else float("nan"),
        precision=tp / n_pred if n_pred else float("nan"),
        recall=tp / n_real if n_real else float("nan"),
        n_true_slip=n_real,
        n_auto_slip=n_pred,
    )
