"""A residual finger policy: the paper's law's action plus a learned, bounded correction.

Why residual: PPO from scratch on the light, pushed grip learned to drop the object (0 of 9 trials
held after 60,416 env steps, docs/results.md "Learned shared policy"), while the law holds some.
Here each finger's tip speed along the contact normal it estimates is ``law speed +
max_correction_mps * c``, ``c`` in [-1, 1] the policy's one output, and the finger's own kinematics,
speed limits and servo anti-windup turn it into joint velocities as for the law
(:class:`~fingers_marl.agents.tip_control.TipSpeedFinger`); a policy whose output layer is zero is
the law exactly, so training starts from the law and moves away from it only where the reward pays
(residual policy learning: Silver et al. 2018, arXiv:1812.06298; Johannink et al. 2019, "Residual
Reinforcement Learning for Robot Control", ICRA).

Decentralised: a finger's policy sees only its own features (:meth:`ResidualLaw.features`): its own
frame grounded on its own rest baseline, its own joints, and its own law's slip statistic ``l``
(which its own predictor's labels made). Nothing of the object, the other fingers or ground truth.

- :class:`ResidualLaw`: one finger's law, its features and the sum;
- :class:`ResidualEnv`: the env for training, a PettingZoo ``ParallelEnv`` of the finger agents whose
  actions are ``c`` and whose observations are the features (scripted humans, raw env inside), and
  whose reward adds :class:`LoadMarginReward` (the margin against the load the trials judge);
- :class:`ResidualFinger`: a :class:`~fingers_marl.agents.baselines.FingerAgent` running a trained
  policy on the raw observation, for the stabilisation trials and the bridge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from fingers_marl.agents.predictors import SlipPredictor, load_predictor
from fingers_marl.agents.pressure import PDC_COUNTS_PER_N
from fingers_marl.agents.slip_control import ControlLaw, SlipPredictiveFinger
from fingers_marl.config import HUMAN_MARGIN_BAND, RewardWeights
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.evaluation import metrics
from fingers_marl.evaluation.stabilize import holding_capacity
from fingers_marl.fingers_env import FingersEnv
from fingers_marl.layout import ObservationLayout
from fingers_marl.learning.policy import PolicyWeights
from fingers_marl.spec.hands import FingerSpec

#: the policy's output: one number per finger, the correction of its tip speed
ACTION_SIZE = 1

#: the largest correction of the tip speed along the normal (m/s): the law's own cap, beta exp(alpha
#: l_max) (2 mm/s, slip_control), so the policy can undo the law's fastest press or double it.
#: Why along the normal and not per joint: a first run with a free correction per joint (0.02 rad/s
#: at most) learned a near-constant bias of every joint, the same on thumb and index, that pivoted
#: or pushed the object out of the grasp (0 of 15 trials held against the law's 4; docs/results.md)
MAX_CORRECTION_MPS = ControlLaw().speed_mps(ControlLaw().l_max)
#: grounded counts are squashed by tanh(counts / this) into the features: the grounded Pdc of 2 N
#: at light contact (PDC_COUNTS_PER_N), about the light grasps' forces (assumption)
FEATURE_COUNTS = 2.0 * PDC_COUNTS_PER_N



@dataclass(frozen=True)
class LoadMarginReward:
    """The residual env's own reward term, per finger and step while the object is held:
    ``r_load_margin = bonus`` if the finger's margin ``rho`` is in ``band``, ``-over * min(rho -
    band[1], over_cap)`` above it, 0 below it (slip and the drop price that side). ``rho`` is the
    finger's mean normal force over the step over the least force that holds the weight *and* the
    human's push at that step (``evaluation.metrics.least_holding_force_n``, ground truth: the reward
    only, never an observation), the margin the stabilisation trials report.

    Why: the raw env's margin and excess-force terms count the weight alone, and pay too little
    against pressing. A policy trained on them (docs/results.md, "Learned shared policy", run 2)
    pressed more than the law (margin median 2.33 against 1.91): after a push the law's force stays
    up (it only presses), and the excess cost 0.1 per step per least force against 2 for a held
    step, so pressing on cost almost nothing while any drop cost the rest of the episode. A penalty
    that saturates (``x / (1 + x)``, session 14) still taught a constant press: where the law's force
    already is (2..3.5 least forces) one more least force cost 0.1..0.25 a step, less than the slip
    it spared. So the cost here is linear, ``over`` (0.5) a step per least force above the band, up
    to ``over_cap`` (3) above it; against the push's load, so the press a push needs is not charged
    while it lasts. ``ResidualEnv`` checks that a held step still pays at least 0 (with
    :data:`RESIDUAL_REWARD`'s slip weight, 0.5), so dropping never beats holding.
    """

    bonus: float = 0.5  # per step a held finger's load margin is in the band (the env's margin weight)
    over: float = 0.5  # per step and per least force above the band
    over_cap: float = 3.0  # the excess above the band is counted up to this many least forces
    band: tuple[float, float] = HUMAN_MARGIN_BAND

    def __post_init__(self) -> None:
        for name in ("bonus", "over"):
            check_positive(f"load_margin.{name}", getattr(self, name), allow_zero=True)
        check_positive("load_margin.over_cap", self.over_cap)
        low, high = self.band
        if not 1.0 <= low < high:
            raise FingersMarlError(f"load_margin.band={self.band!r} is not allowed; it must be (low, high) "
                                   "with 1 <= low < high")

    @property
    def most_cost(self) -> float:
        """The most the term takes from a step."""
        return self.over * self.over_cap

    def term(self, margin: float) -> float:
        """The term for a held finger whose load margin is ``margin`` (``inf`` costs the most)."""
        low, high = self.band
        if margin > high:
            return -self.over * min(margin - high, self.over_cap)
        return self.bonus if margin >= low else 0.0


#: the raw env's reward inside a ``ResidualEnv``: hold and drop as in the env, slip at half its
#: weight (0.5: room for ``LoadMarginReward``'s cost while a held step pays at least 0); its margin
#: and excess-force terms, which count the weight's least force alone, give way to ``LoadMarginReward``
RESIDUAL_REWARD = RewardWeights(slip=0.5, excess_force=0.0, margin=0.0)


class _CorrectedLawFinger(SlipPredictiveFinger):
    """The law whose tip speed gets ``correction_mps`` added before the kinematics."""

    correction_mps = 0.0

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        return super().tip_speed_mps(frame_counts, grounded_counts) + self.correction_mps


class ResidualLaw:
    """One finger: the law on its own predictor, the policy's features, and law plus correction."""

    def __init__(self, finger: FingerSpec, predictor: SlipPredictor, layout: ObservationLayout, *,
                 law: ControlLaw | None = None, max_correction_mps: float = MAX_CORRECTION_MPS) -> None:
        if layout.grounded:
            raise FingersMarlError("layout is grounded; the residual policy takes the raw observation "
                                   "(ground_observations=False) and grounds it on its own baseline")
        check_positive("max_correction_mps", max_correction_mps)
        self.law = _CorrectedLawFinger(finger, predictor, law, layout=layout)
        self.layout, self.max_correction_mps = layout, max_correction_mps
        joints = finger.actuated_joints
        low, high = np.array([j.lower_rad for j in joints]), np.array([j.upper_rad for j in joints])
        self._q_centre, self._q_half = (high + low) / 2.0, (high - low) / 2.0
        self._v_max = np.array([j.max_velocity_rad_s for j in joints])
        self._baseline: np.ndarray | None = None

    @property
    def feature_size(self) -> int:
        return self.layout.frame_len + 2 * self.layout.n_joints + 1

    def reset(self, baseline_counts: np.ndarray) -> None:
        self.law.reset(baseline_counts)
        self._baseline = np.asarray(baseline_counts, dtype=float)
        self.law.correction_mps = 0.0

    def features(self, observation: np.ndarray) -> np.ndarray:
        """The policy's input, in [-1, 1]: grounded frame (tanh-squashed), joint positions over the
        finger's own range, joint speeds over its limits, the law's ``l`` over [l_min, l_max]."""
        if self._baseline is None:
            raise FingersMarlError("call reset(baseline_counts) before features(): the frame is grounded "
                                   "on the finger's own rest baseline")
        lay, law = self.layout, self.law.law
        grounded = np.tanh((observation[lay.frame] - self._baseline) / FEATURE_COUNTS)
        q = (observation[lay.joint_positions] - self._q_centre) / self._q_half
        v = observation[lay.joint_velocities] / self._v_max
        l_scaled = 2.0 * (self.law.l_value - law.l_min) / (law.l_max - law.l_min) - 1.0
        return np.clip(np.concatenate((grounded, q, v, [l_scaled])), -1.0, 1.0).astype(np.float32)

    def act(self, observation: np.ndarray, correction: np.ndarray) -> np.ndarray:
        """Joint velocities (rad/s): the law's, on ``observation``, with ``correction`` (shape (1,), in
        [-1, 1], clipped) times ``max_correction_mps`` added to its tip speed along the normal."""
        c = np.asarray(correction, dtype=float)
        if c.shape != (ACTION_SIZE,):
            raise FingersMarlError(f"correction has shape {c.shape}; the residual policy gives "
                                   f"({ACTION_SIZE},), a tip speed correction")
        self.law.correction_mps = min(max(c.item(), -1.0), 1.0) * self.max_correction_mps
        return self.law.act(observation)


class ResidualFinger:
    """A trained residual policy on one finger, on its raw observation (a ``FingerAgent``)."""

    def __init__(self, residual: ResidualLaw, policy: PolicyWeights) -> None:
        if policy.observation_size != residual.feature_size or policy.action_size != ACTION_SIZE:
            raise FingersMarlError(f"policy takes {policy.observation_size} features and gives "
                                   f"{policy.action_size} actions; this finger needs "
                                   f"{residual.feature_size} and {ACTION_SIZE}")
        self.residual, self.policy = residual, policy

    def reset(self, baseline_counts: np.ndarray) -> None:
        self.residual.reset(baseline_counts)

    def act(self, observation: np.ndarray) -> np.ndarray:
        return self.residual.act(observation, self.policy.act(self.residual.features(observation)))


def residual_fingers(env: FingersEnv, predictor: SlipPredictor, *, law: ControlLaw | None = None,
                     max_correction_mps: float = MAX_CORRECTION_MPS) -> dict[str, ResidualLaw]:
    """A :class:`ResidualLaw` for each finger agent of ``env``, each on its own finger's spec."""
    return {agent: ResidualLaw(env.hand_spec.finger(env.agent_finger[agent]), predictor, env.layout,
                               law=law, max_correction_mps=max_correction_mps)
            for agent in env.finger_agents}


class ResidualEnv(ParallelEnv):
    """The training form: finger agents whose action is the correction ``c`` and whose observation
    is their features; inside, a raw :class:`FingersEnv` (``**env_keywords``, scripted humans,
    ``reward`` by default :data:`RESIDUAL_REWARD`) and each finger's law on the predictor in
    ``predictor_path`` (a ``fingers-marl train`` model file; each process reads its own copy: nothing
    is pickled). A finger's reward is the raw env's plus ``load_margin``'s term; its infos add
    ``load_margin`` (the margin against weight and push) and ``reward_load_margin``."""

    metadata = {"name": "fingers_marl_residual_v0", "render_modes": [], "is_parallelizable": True}
    render_mode = None

    def __init__(self, predictor_path: str | Path, *, max_correction_mps: float = MAX_CORRECTION_MPS,
                 load_margin: LoadMarginReward = LoadMarginReward(), **env_keywords: Any) -> None:
        for name, needed in (("normalize", False), ("humans", "scripted"), ("ground_observations", False)):
            if name in env_keywords and env_keywords[name] != needed:
                raise FingersMarlError(f"{name}={env_keywords[name]!r} is not allowed in a ResidualEnv; "
                                       f"it needs {needed!r}")
        reward = env_keywords.setdefault("reward", RESIDUAL_REWARD)
        worst = reward.slip + reward.excess_force * reward.excess_cap + load_margin.most_cost
        if not reward.hold >= worst:
            raise FingersMarlError(f"reward.hold={reward.hold!r} is not allowed with load_margin="
                                   f"{load_margin!r}; it must be at least slip + excess_force * "
                                   f"excess_cap + load_margin.most_cost = {worst!r} (a held step pays >= 0)")
        self.load_margin = load_margin
        self.env = FingersEnv(**env_keywords)
        self._hand: str | None = None  # the scripted human hand's name, if the scene has one
        self._capacity: metrics.HoldingCapacity | None = None
        self.fingers = residual_fingers(self.env, load_predictor(predictor_path),
                                        max_correction_mps=max_correction_mps)
        self.possible_agents = list(self.env.finger_agents)
        self.agents: list[str] = []
        first = self.fingers[self.possible_agents[0]]
        self._obs_space = spaces.Box(-1.0, 1.0, (first.feature_size,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self._raw: dict[str, np.ndarray] = {}

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._raw, infos = self.env.reset(seed=seed, options=options)
        for agent, finger in self.fingers.items():
            finger.reset(infos[agent]["baseline_counts"])
        task = self.env.task
        self._capacity = holding_capacity(self.env, infos[self.possible_agents[0]]["least_holding_force_n"],
                                          mass_kg=task.world.body_mass_kg(task.scene.object_id))
        self._hand = next((h for h, info in self.env.human_infos.items() if info["role"] == "hand"), None)
        self.agents = list(self.env.agents)
        return self._features(), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        missing = sorted(set(self.agents) - set(actions))
        if missing:
            raise FingersMarlError(f"actions lack agents {missing}; every live finger agent needs one")
        qdot = {agent: self.fingers[agent].act(self._raw[agent], actions[agent]) for agent in self.agents}
        self._raw, rewards, terminations, truncations, infos = self.env.step(qdot)
        self._add_load_margin(rewards, infos)
        self.agents = list(self.env.agents)
        return self._features(), rewards, terminations, truncations, infos

    def _add_load_margin(self, rewards: dict[str, float], infos: dict[str, dict[str, Any]]) -> None:
        """Each finger's margin against its part of the balanced grip that holds the weight and the
        human's push now (``metrics.finger_least_holding_force_n``), and its reward term."""
        wrench = (self.env.human_infos[self._hand]["applied_wrench"] if self._hand is not None
                  else (0.0,) * 6)
        least = metrics.finger_least_holding_force_n(np.array([wrench]), self._capacity,
                                                     len(self.possible_agents))[0]
        for agent, least_n in zip(self.possible_agents, least.tolist(), strict=True):
            info = infos[agent]
            # nothing to hold (a load along the grip axis alone): any force is above the band
            margin = info["mean_normal_force_n"] / least_n if least_n > 0.0 else math.inf
            term = 0.0 if info["dropped"] else self.load_margin.term(margin)
            info["load_margin"], info["reward_load_margin"] = margin, term
            rewards[agent] += term

    def _features(self) -> dict[str, np.ndarray]:
        return {agent: self.fingers[agent].features(obs) for agent, obs in self._raw.items()}

    def close(self) -> None:
        self.env.close()
