"""What a finger agent is to the code that drives it, and the simplest one.

A finger agent sees its own observation (its raw sensor frame and its own joints, laid out as
:class:`~fingers_marl.layout.ObservationLayout` says) and returns its own joint velocities; it never
sees the world or the env. So one agent object runs in the env
(:mod:`fingers_marl.evaluation.stabilize`) and behind the hardware bridge (:mod:`fingers_marl.bridge`).

Two controllers break that rule on purpose, as upper bounds that no real hand could run: the
``oracle`` finger (:class:`~fingers_marl.agents.slip_control.OracleFinger`) is told the true slip
before each ``act``, and ``centralised``
(:class:`~fingers_marl.agents.centralised.CentralisedController`) is one controller for the whole
hand on the env's global state. Both have ``uses_ground_truth = True``; the bridge refuses them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

#: the controllers the project runs: the paper's slip-predictive law (``slip``), the law with a
#: release (``release``), the classical constant-pressure PID (``pressure``), the law on the
#: simulator's true slip (``oracle``), one controller for the whole hand on ground truth
#: (``centralised``), and every finger holding still (``hold``)
CONTROLLERS = ("slip", "release", "pressure", "oracle", "centralised", "hold")
#: the controllers that need a trained slip predictor for the hand's sensor
PREDICTIVE_CONTROLLERS = ("slip", "release")
#: the controllers that read the simulator's ground truth: never through the hardware bridge
GROUND_TRUTH_CONTROLLERS = ("oracle", "centralised")
#: the controllers the hardware bridge can run (each a FingerAgent on its own finger's reading)
BRIDGE_CONTROLLERS = tuple(c for c in CONTROLLERS if c not in GROUND_TRUTH_CONTROLLERS)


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
