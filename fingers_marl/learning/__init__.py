"""Learning a finger policy shared by every finger (issue 21), on each finger's own sensor only.

- :mod:`~fingers_marl.learning.residual`: the residual policy, the paper's law plus a learned,
  bounded correction (:class:`ResidualEnv` to train it, on the raw env's hold, slip and drop terms
  plus :class:`LoadMarginReward`; :class:`ResidualFinger` to run it);
- :mod:`~fingers_marl.learning.policy`: a trained network as arrays in a ``.npz`` (no pickles), its
  deterministic action in numpy, and the export from Stable-Baselines3.

The trainer is ``examples/train_shared_policy.py`` (the optional extra ``learn``); this package
itself needs neither torch nor Stable-Baselines3.
"""

from fingers_marl.learning.policy import PolicyWeights, load_policy, policy_from_sb3
from fingers_marl.learning.residual import (
    MAX_CORRECTION_MPS,
    RESIDUAL_REWARD,
    LoadMarginReward,
    ResidualEnv,
    ResidualFinger,
    ResidualLaw,
    residual_fingers,
)

__all__ = ["MAX_CORRECTION_MPS", "RESIDUAL_REWARD", "LoadMarginReward", "PolicyWeights", "ResidualEnv",
           "ResidualFinger", "ResidualLaw", "load_policy", "policy_from_sb3", "residual_fingers"]
