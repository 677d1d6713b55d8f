"""What a finger agent is to the code that drives it, and the simplest one.

A finger agent sees its own observation (its raw sensor frame and its own joints, laid out as
:class:`~fingers_marl.layout.ObservationLayout` says) and returns its own joint velocities; it never
sees the world or the env. So one agent object runs in the env
(:mod:`fingers_marl.evaluation.stabilize`) and behind the hardware bridge (:mod:`fingers_marl.bridge`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

#: the finger controllers the project runs: the paper's slip-predictive law, or holding still
CONTROLLERS = ("slip", "hold")


class FingerAgent(Protocol):
    """The interface :class:`~fingers_marl.agents.slip_control.SlipPredictiveFinger` has."""

    def reset(self, baseline_counts: np.ndarray) -> None:
        """A new episode, with this finger's rest frame (its grounding baseline)."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """This frame's joint velocities (rad/s) for this finger's actuated joints."""


class HoldFinger:
    """Keeps the initial grasp: every joint at rest (the paper's comparison, ``hold``)."""

    def __init__(self, n_joints: int) -> None:
        self._still = np.zeros(n_joints)

    def reset(self, baseline_counts: np.ndarray) -> None:
        pass

    def act(self, observation: np.ndarray) -> np.ndarray:
        return self._still.copy()
