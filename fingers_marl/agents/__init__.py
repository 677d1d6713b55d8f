"""Finger agents: slip features, slip predictors and their model files, the fast inference path.

Public names (the controller and baselines live beside these modules):

- features: :class:`FeatureConfig`, :class:`FeatureExtractor` (``batch`` for training,
  ``incremental`` for control), :func:`shift_for_horizon`;
- predictors: :func:`make_classifier` (random_forest, gradient_boosting, logistic_regression,
  spectral), :class:`SlipPredictor`, :func:`train_slip_predictor`, :func:`load_predictor`;
- inference: :class:`FastSlipInference` (one frame in, one label out, ONNX).
"""

from fingers_marl.agents.features import FEATURE_KINDS, FeatureConfig, FeatureExtractor, shift_for_horizon
from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import (
    CLASSIFIERS,
    SlipClassifier,
    SlipPredictor,
    SpectralBaseline,
    build_training_set,
    classifier_to_onnx,
    load_predictor,
    make_classifier,
    train_slip_predictor,
)

__all__ = [
    "CLASSIFIERS",
    "FEATURE_KINDS",
    "FastSlipInference",
    "FeatureConfig",
    "FeatureExtractor",
    "SlipClassifier",
    "SlipPredictor",
    "SpectralBaseline",
    "build_training_set",
    "classifier_to_onnx",
    "load_predictor",
    "make_classifier",
    "shift_for_horizon",
    "train_slip_predictor",
]
