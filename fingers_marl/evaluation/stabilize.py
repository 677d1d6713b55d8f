"""Grip stabilisation trials (the paper's Grip Stabilization Evaluation).

Every finger runs its own controller on its own observation; nothing is shared between fingers. A
trial is one episode of the env: it succeeds when the object is still held at the end. Success alone
says little (docs/sources.md section 4), so each trial also reports the settled safety margin of every
finger (its mean, over the last ``settle_window_s``, of its normal force over its force in the balanced
grip that just holds the object's weight and the disturbance of that step, each contact with its own
friction: :func:`fingers_marl.evaluation.metrics.finger_least_holding_force_n`), its normal force
settled (that window's mean) and over the whole episode (``mean_normal_force_n``), the fraction of time
it slipped, the object's largest displacement and, for a dropped object, how it was lost (``failure_mode``).

Controllers (``fingers_marl.agents.baselines.CONTROLLERS``): ``slip`` (the paper's law,
``fingers_marl.agents.slip_control``), ``release`` (the law with a release), ``pressure`` (a PID per
finger on a constant grounded Pdc, ``fingers_marl.agents.pressure``), ``hold`` (every finger keeps its
initial grasp: the baseline the law has to beat when disturbances come), and two upper bounds on
ground truth: ``oracle`` (the law told each step's true slip, from the env's infos) and
``centralised`` (one controller for the hand on ``env.state()``, ``fingers_marl.agents.centralised``).

Sweeps of many trials (on every core, or a Ray cluster) are :mod:`fingers_marl.evaluation.sweep`'s;
their tables and figures :mod:`fingers_marl.evaluation.report`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.baselines import CONTROLLERS, FingerAgent, HoldFinger
from fingers_marl.agents.centralised import CentralisedController, CentralisedParameters
from fingers_marl.agents.humans import DISTURBANCE_PROFILES
from fingers_marl.agents.predictors import SlipPredictor, load_predictor
from fingers_marl.agents.pressure import PressureFinger, PressureParameters
from fingers_marl.agents.slip_control import (
    ControlLaw,
    OracleFinger,
    ReleaseFinger,
    ReleaseParameters,
    SlipPredictiveFinger,
)
from fingers_marl.constants import GRAVITY_MPS2
from fingers_marl.errors import FingersMarlError, check_choice, check_positive
from fingers_marl.evaluation import metrics
from fingers_marl.fingers_env import EnvConfig, FingersEnv
from fingers_marl.scenes.builders import GraspSettings
from fingers_marl.spec.hands import get_hand_spec


@dataclass(frozen=True)
class TrialSpec:
    """One stabilisation episode."""

    task: str
    hand: str
    n_fingers: int
    object_name: str
    human: str
    seed: int
    controller: str = "slip"
    seconds: float = 3.0
    settle_window_s: float = 0.5  # the safety margin is the mean force over this last stretch
    #: the episode starts from a light grasp, each finger pressing 1.3 times the least holding force
    #: (at least ``min_initial_force_n``), a human-like 30 % margin (docs/sources.md section 4): a push
    #: beyond it makes the object slip unless the fingers react (assumption). A sweep's key
    #: (``evaluation.sweep.trial_key``) names every field; the readable ``key`` below does not
    initial_force_ratio: float = 1.3
    min_initial_force_n: float = 1.0  # the grasp builder closes reliably from 1 N (scenes.builders)

    def __post_init__(self) -> None:
        check_choice("controller", self.controller, CONTROLLERS)
        check_choice("human", self.human, DISTURBANCE_PROFILES)
        check_positive("seconds", self.seconds)
        if not self.seconds > self.settle_window_s > 0:
            raise FingersMarlError(f"seconds={self.seconds!r} must exceed settle_window_s="
                                   f"{self.settle_window_s!r} > 0")

    @property
    def key(self) -> str:
        return (f"{self.task}/{self.hand}/{self.n_fingers}/{self.object_name}/{self.human}/"
                f"{self.controller}/{self.seed}")


@dataclass
class TrialTrace:
    """Per-step records of one trial, for plots (time, one column per finger)."""

    time_s: list[float] = field(default_factory=list)
    grounded_pdc: list[list[float]] = field(default_factory=list)
    normal_force_n: list[list[float]] = field(default_factory=list)
    slip: list[list[bool]] = field(default_factory=list)
    displacement_mm: list[float] = field(default_factory=list)
    #: the joint hold's human finger: its contact's normal force per step (empty without one)
    human_force_n: list[float] = field(default_factory=list)
    #: rendered frames per second of simulated time for a video of the trial (None: no frames)
    video_fps: float | None = None
    #: (time_s, (H, W, 3) uint8 image) pairs, when video_fps is set
    video_frames: list[tuple[float, np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.video_fps is not None:
            check_positive("video_fps", self.video_fps)


@dataclass(frozen=True)
class ControllerParameters:
    """Every controller's parameters for a trial (each field's defaults are its class's)."""

    law: ControlLaw = ControlLaw()  # slip, release, oracle
    release: ReleaseParameters = ReleaseParameters()
    pressure: PressureParameters = PressureParameters()
    centralised: CentralisedParameters = CentralisedParameters()


#: a trial's controllers: one agent per finger, or one controller for the hand
Controllers = dict[str, FingerAgent] | CentralisedController


def run_trial(spec: TrialSpec, predictors: dict[str, SlipPredictor] | None = None,
              law: ControlLaw | None = None, *, trace: TrialTrace | None = None,
              params: ControllerParameters | None = None,
              make_agents: Callable[[FingersEnv], dict[str, FingerAgent]] | None = None) -> dict[str, Any]:
    """Run one episode; returns the trial's figures (a JSON-able dict). ``law``, if given, replaces
    ``params.law``; ``make_agents``, if given, makes each finger agent's controller from the trial's env
    instead of ``spec.controller`` (a learned policy, ``fingers_marl.learning``)."""
    params = params or ControllerParameters()
    if law is not None:
        params = replace(params, law=law)
    grasp = GraspSettings(initial_force_ratio=spec.initial_force_ratio,
                          min_initial_force_n=spec.min_initial_force_n)
    env = FingersEnv(EnvConfig(task=spec.task, hand=spec.hand, fingers=spec.n_fingers,
                               object=spec.object_name, human=spec.human, humans="agents", grasp=grasp))
    try:
        observations, infos = env.reset(seed=spec.seed)
        agents = env.finger_agents
        pdc = env.layout.channels["pdc"].start
        controllers = (make_agents(env) if make_agents is not None
                       else _controllers(spec, env, predictors, params))
        baselines = {agent: infos[agent]["baseline_counts"] for agent in agents}
        _reset(controllers, baselines)
        steps = int(round(spec.seconds / env.dt_s))
        window = max(1, int(round(spec.settle_window_s / env.dt_s)))
        record = _Record(steps, len(agents), _schedule(env, infos), _hand_agent(env),
                         np.array(infos[agents[0]]["object_position_m"]),
                         np.array(infos[agents[0]]["object_orientation_xyzw"]))
        forces, slips, displacement = record.forces, record.slips, record.displacement
        least = infos[agents[0]]["least_holding_force_n"]
        capacity = holding_capacity(env, least)
        # env steps between video frames (0: no video)
        video_every = (max(1, int(round(1.0 / (trace.video_fps * env.dt_s))))
                       if trace is not None and trace.video_fps else 0)
        human_finger = next((a for a, role in env.human_role.items() if role == "finger"), None)
        dropped_at = None
        done = 0
        for k in range(steps):
            actions = _act(controllers, observations, infos, env)
            observations, _, terminations, truncations, infos = env.step(actions)
            record.add(k, infos, agents)
            first = infos[agents[0]]
            if trace is not None:
                trace.time_s.append(first["time_s"])
                trace.grounded_pdc.append([float(observations[a][pdc] - baselines[a][pdc]) for a in agents])
                trace.normal_force_n.append(forces[k].tolist())
                trace.slip.append(slips[k].tolist())
                trace.displacement_mm.append(float(displacement[k]))
                if human_finger is not None:
                    trace.human_force_n.append(float(infos[human_finger]["normal_force_n"]))
                if video_every and k % video_every == 0:
                    trace.video_frames.append((first["time_s"], env.render("rgb_array")))
            done = k + 1
            if first["dropped"]:
                dropped_at = first["time_s"]
                record.lost(first)
            if any(terminations.values()) or any(truncations.values()):
                break
    finally:
        env.close()
    settled = forces[max(0, done - window):done].mean(axis=0) if done else np.zeros(forces.shape[1])
    episode_mean = forces[:done].mean(axis=0) if done else np.zeros(forces.shape[1])
    least_now = metrics.finger_least_holding_force_n(record.wrench[:done], capacity, forces.shape[1])
    margin = metrics.settled_margin(forces[:done], least_now, window) if done else np.zeros(forces.shape[1])
    return {
        "key": spec.key, **asdict(spec),
        "success": dropped_at is None,
        "dropped_at_s": dropped_at,
        "steps": done,
        "least_holding_force_n": float(least),
        "safety_margin": margin.round(4).tolist(),
        "failure_mode": None if dropped_at is None else record.failure_mode(env),
        "settled_normal_force_n": settled.round(4).tolist(),
        "mean_normal_force_n": episode_mean.round(4).tolist(),
        "slip_fraction": slips[:done].mean(axis=0).round(4).tolist() if done else [],
        "max_displacement_mm": float(displacement[:done].max()) if done else 0.0,
        "fingers": list(agents),
        **record.figures(done, env.dt_s, env.object_spec.contact_stiffness_n_per_m),
    }


def _hand_agent(env: FingersEnv) -> str | None:
    """The human hand's agent (it disturbs the object), if the episode has one."""
    return next((a for a, role in env.human_role.items() if role == "hand"), None)


def holding_capacity(env: FingersEnv, least_for_weight_n: float, *,
                     mass_kg: float | None = None) -> metrics.HoldingCapacity:
    """The scene's friction per newton pressed: the contacts' coefficients from the task's least
    force for the weight (m g over their sum), the torsional friction of the hand's pads (PyBullet
    combines a pad's spinning friction with the object's lateral friction, docs/sources.md section 5;
    a partner's, a wall or a human finger, is not counted) and each finger's share of the balanced
    grip's force (the scene's ``force_shares``). ``mass_kg``: the episode's mass where it was
    randomised (None: the scene's built mass, as in the trials)."""
    world = env.task.world
    if mass_kg is None:
        mass_kg = env.task.scene.object_mass_kg
    gravity = world.gravity_direction * GRAVITY_MPS2
    hand = get_hand_spec(env.config.hand)
    spinning = sum(hand.finger(env.agent_finger[a]).tip.spinning_friction_m for a in env.finger_agents)
    shares = env.task.scene.force_shares
    return metrics.HoldingCapacity(weight_n=mass_kg * gravity, grip_axis=env.task.scene.grip_axis,
                                   friction_sum=mass_kg * GRAVITY_MPS2 / least_for_weight_n,
                                   spinning_sum_m=spinning * env.object_spec.lateral_friction,
                                   force_shares=None if shares is None else
                                   np.array([shares[env.agent_finger[a]] for a in env.finger_agents]))


def _schedule(env: FingersEnv, infos: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The disturbance events the human hand drew for this episode (none without one)."""
    hands = [a for a, role in env.human_role.items() if role == "hand"]
    return list(infos[hands[0]].get("schedule", [])) if hands else []


@dataclass
class _Record:
    """A trial's per-step ground truth (one column per finger), and the figures made of it."""

    steps: int
    n_fingers: int
    schedule: list[dict[str, Any]]
    hand_agent: str | None  # the human hand disturbing the object, if any
    start_position_m: np.ndarray
    start_orientation_xyzw: np.ndarray

    def __post_init__(self) -> None:
        shape = (self.steps, self.n_fingers)
        self.forces, self.slips, self.slip_speed = np.zeros(shape), np.zeros(shape, bool), np.zeros(shape)
        self.displacement, self.time_s = np.zeros(self.steps), np.zeros(self.steps)
        self.wrench = np.zeros((self.steps, 6))
        self.lost_pose: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, k: int, infos: dict[str, dict[str, Any]], agents: list[str]) -> None:
        self.forces[k] = [infos[a]["mean_normal_force_n"] for a in agents]
        self.slips[k] = [infos[a]["slip"] for a in agents]
        self.slip_speed[k] = [infos[a]["slip_speed_mps"] for a in agents]
        self.displacement[k] = infos[agents[0]]["object_displacement_m"] * 1e3
        self.time_s[k] = infos[agents[0]]["time_s"]
        if self.hand_agent is not None:
            self.wrench[k] = infos[self.hand_agent]["applied_wrench"]

    def lost(self, info: dict[str, Any]) -> None:
        """The object's pose at the step the drop rule fired."""
        if self.lost_pose is None:
            self.lost_pose = (np.array(info["object_position_m"]), np.array(info["object_orientation_xyzw"]))

    def failure_mode(self, env: FingersEnv) -> str:
        position, orientation = self.lost_pose
        cosine = min(abs(float(orientation @ self.start_orientation_xyzw)), 1.0)
        return metrics.failure_mode(position - self.start_position_m, 2.0 * np.arccos(cosine),
                                    env.object_spec.turning_radius_m, env.task.world.gravity_direction,
                                    env.config.drop_distance_m)

    def figures(self, done: int, dt_s: float, stiffness_n_per_m: float | None) -> dict[str, Any]:
        """Per finger: slip distance, reaction latency after each true slip, indentation; per
        disturbance event, settling time and overshoot (:mod:`fingers_marl.evaluation.metrics`)."""
        done = max(done, 1)
        forces, time_s = self.forces[:done], self.time_s[:done]
        ran = [e for e in self.schedule if e["start_s"] < time_s[-1]]  # events the episode reached
        settling = metrics.settling_after(forces, time_s, [(e["start_s"], e["end_s"]) for e in ran])
        latency = metrics.reaction_latency_s(self.slips[:done], forces, dt_s)
        indentation = metrics.indentation_m(forces, stiffness_n_per_m)
        slid = metrics.slip_distance_m(self.slip_speed[:done], dt_s)
        return {
            "slip_distance_mm": (slid * 1e3).round(4).tolist(),
            "reaction_latency_ms": [[round(v * 1e3, 1) for v in finger] for finger in latency],
            "indentation_mm": None if indentation is None else (indentation * 1e3).round(3).tolist(),
            "disturbances": [{**event, **figures} for event, figures in zip(ran, settling, strict=True)],
        }


def _reset(controllers: Controllers, baselines: dict[str, np.ndarray]) -> None:
    if isinstance(controllers, CentralisedController):
        controllers.reset(baselines)
    else:
        for agent, baseline in baselines.items():
            controllers[agent].reset(baseline)


def _act(controllers: Controllers, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]],
         env: FingersEnv) -> dict[str, np.ndarray]:
    """This step's actions: the centralised controller on every observation and the global state,
    or each finger's agent on its own observation (the oracle told its finger's true slip first,
    from the infos of the step that made the observation)."""
    if isinstance(controllers, CentralisedController):
        return controllers.act(observations, env.state())
    actions = {}
    for agent, controller in controllers.items():
        if isinstance(controller, OracleFinger):
            controller.observe_truth(infos[agent]["slip"])
        actions[agent] = controller.act(observations[agent])
    return actions


def _controllers(spec: TrialSpec, env: FingersEnv, predictors: dict[str, SlipPredictor] | None,
                 params: ControllerParameters) -> Controllers:
    """Each finger agent's controller, on its own observation only; or, for ``centralised``, the
    one controller of the hand."""
    hand = get_hand_spec(spec.hand)
    fingers = {agent: hand.finger(env.agent_finger[agent]) for agent in env.finger_agents}
    name, layout = spec.controller, env.layout
    if name == "hold":
        return {agent: HoldFinger(layout.n_joints) for agent in fingers}
    if name == "pressure":
        return {agent: PressureFinger(f, params.pressure, layout=layout) for agent, f in fingers.items()}
    if name == "oracle":
        return {agent: OracleFinger(f, params.law, layout=layout) for agent, f in fingers.items()}
    if name == "centralised":
        return CentralisedController(fingers, env.object_spec, env.task.scene.object_mass_kg,
                                     env.state_layout, params.centralised, layout=layout)
    sensor = env.sensor_spec.name
    if predictors is None or sensor not in predictors:
        raise FingersMarlError(f"controller {name!r} needs a predictor for sensor {sensor!r}; "
                               "run `fingers-marl train`")
    predictor = predictors[sensor]
    if name == "release":
        return {agent: ReleaseFinger(f, predictor, params.law, params.release, layout=layout)
                for agent, f in fingers.items()}
    return {agent: SlipPredictiveFinger(f, predictor, params.law, layout=layout)
            for agent, f in fingers.items()}


def load_predictors(models_dir: str | Path) -> dict[str, SlipPredictor]:
    """Every ``SENSOR.model`` in ``models_dir``, keyed by sensor."""
    found = {}
    for path in sorted(Path(models_dir).glob("*.model")):
        found[path.stem] = load_predictor(path, sensor=path.stem)
    return found
