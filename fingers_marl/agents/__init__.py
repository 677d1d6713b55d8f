"""Finger agents: slip features and predictors, fast inference (the controller and baselines live beside them)."""
