"""Per-fingertip contact state: what the world measures each physics step.

It is the one interface between the physics (``world``) and the sensor models (``sensors``):
sensors turn it into BioTac counts; evaluation reads its ground truth. Every array has one row
per fingertip of the hand, in the hand's finger order.

Frames: vectors marked ``_tip`` are in the fingertip (sensor) frame of Lin et al. 2013
(x along the finger toward its end, the pad facing -z); vectors marked ``_world`` are in the
world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fingers_marl.constants import PAD_NORMAL_TIP


@dataclass(frozen=True)
class ContactState:
    """Contact of every fingertip at one physics step (arrays, one row per fingertip)."""

    #: sum of contact normal forces on the tip, N, shape (n,), >= 0
    normal_force_n: np.ndarray
    #: friction force the contacts exert on the tip, tip frame, N, shape (n, 3)
    tangential_force_tip_n: np.ndarray
    #: normal-force-weighted contact location on the tip surface, tip frame, m, shape (n, 3)
    location_tip_m: np.ndarray
    #: outward surface normal of the tip at the contact (from the tip into the touched body),
    #: force-weighted, tip frame, unit, shape (n, 3); pressing harder means moving along it
    normal_tip: np.ndarray
    #: velocity of the tip's surface relative to the touched body at the contact, tangential part,
    #: tip frame, m/s, shape (n, 3)
    sliding_velocity_tip_mps: np.ndarray
    #: combined Coulomb friction coefficient of the contacts (force-weighted), shape (n,)
    friction_coefficient: np.ndarray
    #: True where the tip touches anything, shape (n,)
    in_contact: np.ndarray
    #: ground truth: in contact and sliding faster than constants.SLIP_SPEED_THRESHOLD_MPS, shape (n,)
    slip: np.ndarray

    @property
    def n_tips(self) -> int:
        return int(self.normal_force_n.shape[0])

    @property
    def tangential_force_magnitude_n(self) -> np.ndarray:
        return np.linalg.norm(self.tangential_force_tip_n, axis=1)

    @property
    def slip_speed_mps(self) -> np.ndarray:
        return np.linalg.norm(self.sliding_velocity_tip_mps, axis=1)

    @property
    def friction_utilization(self) -> np.ndarray:
        """|Ft| / (mu N): 0 when the tip sticks with no load, 1 at the Coulomb limit (0 off contact)."""
        limit = self.friction_coefficient * self.normal_force_n
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(limit > 0, self.tangential_force_magnitude_n / limit, 0.0)
        return ratio

    def select(self, rows: list[int] | np.ndarray) -> ContactState:
        """The contact state of some fingertips only (e.g. the active fingers, for their sensors)."""
        return ContactState(
            normal_force_n=self.normal_force_n[rows],
            tangential_force_tip_n=self.tangential_force_tip_n[rows],
            location_tip_m=self.location_tip_m[rows],
            normal_tip=self.normal_tip[rows],
            sliding_velocity_tip_mps=self.sliding_velocity_tip_mps[rows],
            friction_coefficient=self.friction_coefficient[rows],
            in_contact=self.in_contact[rows],
            slip=self.slip[rows],
        )

    @staticmethod
    def empty(n_tips: int) -> ContactState:
        """No tip touches anything."""
        zeros3 = np.zeros((n_tips, 3))
        normals = np.zeros((n_tips, 3))
        normals[:] = PAD_NORMAL_TIP
        return ContactState(
            normal_force_n=np.zeros(n_tips),
            tangential_force_tip_n=zeros3.copy(),
            location_tip_m=zeros3.copy(),
            normal_tip=normals,
            sliding_velocity_tip_mps=zeros3.copy(),
            friction_coefficient=np.zeros(n_tips),
            in_contact=np.zeros(n_tips, dtype=bool),
            slip=np.zeros(n_tips, dtype=bool),
        )
