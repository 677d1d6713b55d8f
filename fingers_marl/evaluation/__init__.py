"""Evaluation: automatic labels, tactile datasets (HDF5), predictor training and evaluation.

Public names: label codes and :func:`automatic_labels`, :func:`label_agreement`;
:class:`DatasetWriter`, :class:`DatasetReader`, :func:`iter_trials`, :func:`import_recording` (a
CSV recording in; ``import_csv`` is its old name, a thin call of it), :func:`export_csv`,
:class:`Trial`, :class:`TrialMeta`; :func:`evaluate_predictors`, :class:`EvaluationConfig`,
:func:`train_from_datasets`. Data collection with the simulator lives in ``collection``; stabilisation
trials in ``stabilize``, sweeps of them (process pool or Ray, resumable) in ``sweep``, their tables and
figures in ``report``.
"""

from fingers_marl.evaluation.datasets import (
    DatasetReader,
    DatasetWriter,
    Trial,
    TrialMeta,
    export_csv,
    iter_trials,
    synthetic_trial,
)
from fingers_marl.evaluation.labels import (
    CONTACT,
    LABEL_NAMES,
    NO_CONTACT,
    SLIP,
    LabelConfig,
    automatic_labels,
    label_agreement,
)
from fingers_marl.evaluation.predictor_eval import EvaluationConfig, evaluate_predictors, train_from_datasets
from fingers_marl.evaluation.real_data import import_csv, import_recording

__all__ = [
    "CONTACT",
    "LABEL_NAMES",
    "NO_CONTACT",
    "SLIP",
    "DatasetReader",
    "DatasetWriter",
    "EvaluationConfig",
    "LabelConfig",
    "Trial",
    "TrialMeta",
    "automatic_labels",
    "evaluate_predictors",
    "export_csv",
    "import_csv",
    "import_recording",
    "iter_trials",
    "label_agreement",
    "synthetic_trial",
    "train_from_datasets",
]
