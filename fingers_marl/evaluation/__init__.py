"""Evaluation: automatic labels, tactile datasets, predictor evaluation."""
