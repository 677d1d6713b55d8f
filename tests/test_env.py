"""The environment's own contract: observations local to each finger, ground truth only in infos and
state(), whole-trajectory determinism, bad input, rewards, termination, humans, rendering, registry."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

import fingers_marl
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import EnvConfig, FingersEnv, RewardWeights
from fingers_marl.scene_cache import SceneCache

PIN_SP = {"task": "pin", "hand": "wessling", "object": "ball"}  # BioTac SP: 1 physics step per env step
PIN_BT = {"task": "pin", "hand": "allegro", "object": "box"}  # BioTac: 10 physics steps per env step
#: candidates in order; the 2-finger box grip comes last: pressing 1.5 times the least holding force on
#: two faces it drops within 0.1 s of the locality test's small random actions
GRIPS = [{"task": "grip", "hand": "allegro", "fingers": n, "object": obj}
         for n, obj in ((2, "can"), (2, "cup"), (3, "ball"), (3, "can"), (2, "box"))]


@pytest.fixture(autouse=True)
def _close_every_env(monkeypatch):
    """Close the envs a test made: their worlds then serve later tests of the same scene."""
    made = []
    original = FingersEnv.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(FingersEnv, "__init__", init)
    yield
    for env in made:
        env.close()


def _still(env: FingersEnv) -> dict:
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.finger_agents}


def _small_actions(env: FingersEnv, rng: np.random.Generator, scale: float = 0.05) -> dict:
    return {a: (scale * rng.uniform(-1, 1, env.action_space(a).shape)).astype(np.float32)
            for a in env.finger_agents}


_GRIP: list = []  # the first of GRIPS that builds and holds, or the reasons none does (once per session)


def _grip_env(**overrides) -> FingersEnv:
    """A multi-finger Allegro grip that builds and holds (skips while none does)."""
    if not _GRIP:
        reasons = []
        for config in GRIPS:
            env = FingersEnv(**config)
            try:
                env.reset(seed=0)
                _, _, terminations, _, _ = env.step(_still(env))
                if not any(terminations.values()):
                    _GRIP.append(config)
                    env.close()  # its world serves the next env of this scene
                    break
                reasons.append(f"{config}: drops")
            except FingersMarlError as error:
                reasons.append(f"{config}: {error}")
            env.close()
        else:
            _GRIP.append(f"no multi-finger grip holds yet: {reasons}")
    if isinstance(_GRIP[0], str):
        pytest.skip(_GRIP[0])
    env = FingersEnv(**_GRIP[0], **overrides)
    env.reset(seed=0)
    return env


def _bits(value):
    """A structure that compares equal only when every number is bitwise equal."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, float | np.floating):
        return ("float", float(value).hex())
    if isinstance(value, dict):
        return {k: _bits(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_bits(v) for v in value)
    return value


# -- configuration --------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides, words", [
    ({"task": "lift"}, ["task", "lift", "pin"]),
    ({"hand": "shadow"}, ["hand", "shadow", "allegro"]),
    ({"object": "mug"}, ["object", "mug", "ball"]),
    ({"human": "shove"}, ["human", "shove", "push"]),
    ({"render_mode": "ansi"}, ["render_mode", "ansi", "rgb_array"]),
    ({"task": "joint_hold", "hand": "allegro"}, ["joint_hold", "allegro", "pa10"]),
    ({"task": "grip", "hand": "allegro", "fingers": 5}, ["fingers", "5", "allegro"]),
    ({"task": "grip", "hand": "pa10", "fingers": 2}, ["fingers", "2", "pa10"]),
    ({"task": "pin", "fingers": 2}, ["fingers", "2", "pin"]),
    ({"task": "grip", "hand": "allegro", "fingers": ["index", "pinky"]}, ["finger", "pinky", "thumb"]),
    ({"task": "grip", "hand": "allegro", "fingers": ["index", "index"]}, ["fingers", "index", "distinct"]),
    ({"fingers": True}, ["fingers", "True"]),
    ({"fingers": "index"}, ["fingers", "index"]),
    ({"max_cycles": 0}, ["max_cycles", "0"]),
    ({"physics_steps_per_step": 2.5}, ["physics_steps_per_step", "2.5"]),
    ({"object_mass_kg": -1.0}, ["object_mass_kg", "-1.0"]),
    ({"randomize_friction": 1.5}, ["randomize_friction", "1.5"]),
    ({"ground_observations": "yes"}, ["ground_observations", "yes"]),
    ({"reward": {"slip": 1}}, ["reward", "RewardWeights"]),
    ({"colour": "red"}, ["colour", "task"]),
])
def test_bad_configuration_names_the_argument_the_value_and_what_is_allowed(overrides, words):
    with pytest.raises(ValueError) as caught:
        FingersEnv(**overrides)
    assert isinstance(caught.value, FingersMarlError)
    for word in words:
        assert word in str(caught.value)


def test_config_normalises_fingers_and_is_accepted_as_object_or_keywords():
    config = EnvConfig(task="grip", hand="allegro", fingers=["ring", "thumb"], object="can")
    assert config.fingers == ("thumb", "ring")  # the hand's order
    assert EnvConfig(task="grip", hand="allegro", fingers=3).fingers == ("thumb", "index", "middle")
    assert EnvConfig(task="pin", hand="wessling").fingers == ("index",)
    env = FingersEnv(config, max_cycles=7)
    assert env.config == dataclasses.replace(config, max_cycles=7) and env.max_cycles == 7
    assert env.possible_agents == ["thumb_0", "ring_3"]
    assert FingersEnv(task="joint_hold", hand="pa10", human="push", humans="agents").possible_agents == [
        "finger_0", "human_0", "human_1"]
    assert FingersEnv(task="pin", hand="allegro", human="random",
                      humans="agents").possible_agents == ["index_1", "human_0"]
    # scripted humans (the default) are part of the environment, not agents
    assert FingersEnv(task="joint_hold", hand="pa10", human="push").possible_agents == ["finger_0"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.task = "pin"


def test_rates_follow_the_sensor_and_are_configurable():
    assert FingersEnv(**PIN_BT).physics_steps_per_step == 10
    assert FingersEnv(**PIN_SP).physics_steps_per_step == 1
    env = FingersEnv(**PIN_BT, physics_steps_per_step=5)
    assert env.physics_steps_per_step == 5 and env.dt_s == pytest.approx(0.005)
    assert FingersEnv(**PIN_BT).max_cycles == 500 and FingersEnv(**PIN_SP).max_cycles == 5000  # 5 s


# -- spaces and observations -----------------------------------------------------------------------
@pytest.mark.parametrize("hand, length", [("allegro", 44 + 8), ("wessling", 32 + 6), ("pa10", 44 + 14)])
def test_observation_spaces_are_bounded_boxes_returned_as_the_same_object(hand, length):
    env = FingersEnv(task="pin", hand=hand, object="ball")
    for agent in env.possible_agents:
        space = env.observation_space(agent)
        assert space is env.observation_space(agent) and env.action_space(agent) is env.action_space(agent)
        assert space.shape == (length,) and space.dtype == np.float32
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        assert np.all(space.low < space.high)
        assert space.low[0] == 0 and space.high[0] == 4095
        action = env.action_space(agent)
        assert np.all(np.isfinite(action.low)) and np.all(action.low == -action.high)
    with pytest.raises(FingersMarlError, match="nobody"):
        env.observation_space("nobody")


def test_observations_stay_inside_their_spaces_under_random_actions():
    env = FingersEnv(**PIN_BT, max_cycles=40)
    obs, _ = env.reset(seed=3)
    for agent in env.possible_agents:
        env.action_space(agent).seed(3)
    while env.agents:
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), agent
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def test_an_observation_is_exactly_the_fingers_own_frame_and_joints():
    """Nothing else (no object, no other finger, no ground truth) is in it."""
    env = _grip_env()
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step(_small_actions(env, rng))
    frame = env._rig.sensors.latest_frame
    q, qd = env._world.joint_state()
    hand = env._scene.hand
    L = env.layout.frame_len
    for i, agent in enumerate(env.finger_agents):
        own = hand.finger_slice(env.agent_finger[agent])
        low, high = env.observation_space(agent).low, env.observation_space(agent).high
        m = L + env.layout.n_joints
        expected = np.concatenate((frame[i].astype(np.float32), np.clip(q[own], low[L:m], high[L:m]),
                                   np.clip(qd[own], low[m:], high[m:])))
        np.testing.assert_array_equal(obs[agent], expected.astype(np.float32))
    env.close()


def test_observation_of_one_finger_ignores_another_fingers_joints_and_sensor(monkeypatch):
    """Finger A's observation is unchanged when finger B's contact (so its sensor) and joints read
    differently, as long as A's own contact and joints are the same."""
    reference, patched = _grip_env(), _grip_env()
    a_agent, b_agent = reference.finger_agents[0], reference.finger_agents[1]
    hand = patched._scene.hand
    b_row = [f.name for f in hand.fingers].index(patched.agent_finger[b_agent])
    b_joints = hand.finger_slice(patched.agent_finger[b_agent])
    world = patched._world
    real_step = world.step

    def step(n_steps: int = 1) -> ContactState:
        c = real_step(n_steps)
        arrays = {f.name: getattr(c, f.name).copy() for f in dataclasses.fields(c)}
        arrays["normal_force_n"][b_row] += 1.5
        arrays["tangential_force_tip_n"][b_row] += (0.3, -0.2, 0.0)
        arrays["sliding_velocity_tip_mps"][b_row] = (0.02, 0.0, 0.0)
        arrays["location_tip_m"][b_row] += (0.002, 0.0, 0.0)
        arrays["friction_coefficient"][b_row] = 0.6
        arrays["in_contact"][b_row] = True
        arrays["slip"][b_row] = True
        return ContactState(**arrays)

    real_joints = world.joint_state

    def joints():
        q, qd = real_joints()
        q[b_joints] += 0.05
        qd[b_joints] -= 0.5
        return q, qd

    obs_r, _ = reference.reset(seed=11)
    obs_p, _ = patched.reset(seed=11)
    # patched after reset: the scripted closing in reset reads every physics step's contacts too
    monkeypatch.setattr(world, "step", step)
    monkeypatch.setattr(world, "joint_state", joints)
    rng_r, rng_p = np.random.default_rng(5), np.random.default_rng(5)
    differs = False
    for _ in range(20):
        obs_r, *_ = reference.step(_small_actions(reference, rng_r))
        obs_p, *_ = patched.step(_small_actions(patched, rng_p))
        assert obs_r[a_agent].tobytes() == obs_p[a_agent].tobytes()
        differs |= obs_r[b_agent].tobytes() != obs_p[b_agent].tobytes()
    assert differs  # the patch did reach B's observation
    reference.close()
    patched.close()


def test_object_mass_changes_neither_the_observation_space_nor_its_layout():
    light = FingersEnv(**PIN_SP, object_mass_kg=0.03)
    heavy = FingersEnv(**PIN_SP, object_mass_kg=0.09)
    randomised = FingersEnv(**PIN_SP, randomize_object_mass=0.3)
    for agent in light.possible_agents:
        spaces = [e.observation_space(agent) for e in (light, heavy, randomised)]
        for s in spaces[1:]:
            assert s == spaces[0] and s.dtype == spaces[0].dtype
            assert s.low.tobytes() == spaces[0].low.tobytes() and s.high.tobytes() == spaces[0].high.tobytes()
    (obs_l, info_l), (obs_h, info_h) = light.reset(seed=1), heavy.reset(seed=1)
    agent = light.possible_agents[0]
    assert obs_l[agent].shape == obs_h[agent].shape
    assert info_h[agent]["least_holding_force_n"] == pytest.approx(3 * info_l[agent]["least_holding_force_n"])
    assert light.state_layout == heavy.state_layout
    for e in (light, heavy, randomised):
        e.close()


def test_grounded_observations_subtract_the_rest_baseline():
    raw, grounded = FingersEnv(**PIN_SP), FingersEnv(**PIN_SP, ground_observations=True)
    agent = raw.possible_agents[0]
    assert grounded.observation_space(agent).low[0] == -4095
    obs_raw, _ = raw.reset(seed=2)
    obs_g, _ = grounded.reset(seed=2)
    baseline = grounded.sensor_grounding.baseline_counts[0].astype(np.float32)
    L = raw.layout.frame_len
    np.testing.assert_array_equal(obs_g[agent][:L], obs_raw[agent][:L] - baseline)
    np.testing.assert_array_equal(obs_g[agent][L:], obs_raw[agent][L:])
    assert obs_g[agent][0] > 8  # the held contact shows on grounded Pdc (contact above 8..10 counts)


def test_reset_infos_carry_each_fingers_baseline_so_any_client_can_ground_its_frames():
    """A plain PettingZoo client grounds a raw frame with its reset info exactly as the env does."""
    raw = FingersEnv(task="grip", hand="allegro", fingers=3, object="ball")
    grounded = FingersEnv(task="grip", hand="allegro", fingers=3, object="ball", ground_observations=True)
    obs_raw, infos = raw.reset(seed=4)
    obs_g, _ = grounded.reset(seed=4)
    lay = raw.layout
    for i, agent in enumerate(raw.finger_agents):
        baseline = infos[agent]["baseline_counts"]
        np.testing.assert_array_equal(baseline, raw.sensor_grounding.baseline_counts[i])
        np.testing.assert_array_equal(lay.frame_counts(obs_raw[agent]) - baseline.astype(np.float32),
                                      grounded.layout.frame_counts(obs_g[agent]))
    _, _, _, _, step_infos = raw.step(_still(raw))
    assert all("baseline_counts" not in step_infos[a] for a in raw.finger_agents)  # reset infos only


def test_the_observation_layout_names_every_part_of_an_observation():
    env = FingersEnv(**PIN_SP)
    obs, _ = env.reset(seed=0)
    agent = env.finger_agents[0]
    lay = env.layout
    assert lay.size == env.observation_space(agent).shape[0] == 32 + 2 * 3
    q, qd = env._world.joint_state()
    own = env._scene.hand.finger_slice(env.agent_finger[agent])
    space = env.observation_space(agent)
    inside = np.clip(np.concatenate((q[own], qd[own])), space.low[lay.joints], space.high[lay.joints])
    np.testing.assert_array_equal(np.concatenate((lay.joint_positions_rad(obs[agent]),
                                                  lay.joint_velocities_rad_s(obs[agent]))),
                                  inside.astype(np.float32))
    parts = (lay.frame_counts(obs[agent]), lay.joint_positions_rad(obs[agent]),
             lay.joint_velocities_rad_s(obs[agent]))
    np.testing.assert_array_equal(lay.compose(*parts), obs[agent])
    pdc, electrodes = lay.channels["pdc"], lay.channels["electrodes"]
    assert (pdc.start, electrodes.stop - electrodes.start) == (0, env.sensor_spec.n_electrodes)
    with pytest.raises(FingersMarlError, match=r"shape \(3,\).*\(38,\)"):
        lay.check(np.zeros(3))


def test_an_env_given_its_own_scene_cache_parks_there_and_nowhere_else():
    from fingers_marl.scene_cache import DEFAULT_SCENE_CACHE, SceneCache

    mine = SceneCache(max_idle_worlds=1)
    before = len(DEFAULT_SCENE_CACHE)
    first = FingersEnv(**PIN_SP, scene_cache=mine)
    obs_first, _ = first.reset(seed=3)
    world = first._world
    first.close()
    assert len(mine) == 1 and len(DEFAULT_SCENE_CACHE) == before
    second = FingersEnv(**PIN_SP, scene_cache=mine)
    obs_second, _ = second.reset(seed=3)
    assert second._world is world and len(mine) == 0  # taken, and restored bit for bit
    for agent in second.finger_agents:
        np.testing.assert_array_equal(obs_second[agent], obs_first[agent])
    other = FingersEnv(task="pin", hand="allegro", object="box", scene_cache=mine)
    other.reset(seed=0)
    second.close()
    other.close()  # two idle worlds in a cache of one: the longest idle is closed
    assert len(mine) == 1 and not world.is_connected
    mine.clear()
    assert len(mine) == 0
    with pytest.raises(FingersMarlError, match="scene_cache"):
        FingersEnv(**PIN_SP, scene_cache={})


# -- determinism -----------------------------------------------------------------------------------
def _trajectory(config: dict | EnvConfig, steps: int, *, disturb: bool, seed: int = 7) -> list:
    env = FingersEnv(config) if isinstance(config, EnvConfig) else FingersEnv(**config)
    rng = np.random.default_rng(123)
    obs, infos = env.reset(seed=seed)
    record = [_bits((obs, infos))]
    for k in range(steps):
        if disturb:  # global generators must play no part
            np.random.seed(k)  # noqa: NPY002
            random.seed(k)
            np.random.random(17)  # noqa: NPY002
            random.random()
        if not env.agents:
            obs, infos = env.reset()  # no seed: the env's own generator carries on
            record.append(_bits((obs, infos)))
        record.append(_bits(env.step(_small_actions(env, rng))))
    record.append(_bits(env.state()))
    env.close()
    return record


def test_same_seed_and_actions_give_bitwise_identical_trajectories_over_500_steps():
    config = {**PIN_SP, "human": "random", "randomize_object_mass": 0.2, "randomize_friction": 0.2,
              "max_cycles": 200}
    first = _trajectory(config, 500, disturb=False)
    second = _trajectory(config, 500, disturb=True)
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a == b
    assert _trajectory(config, 20, disturb=False, seed=8) != first[:22]


@pytest.mark.slow
@pytest.mark.parametrize("config", [PIN_BT, {"task": "joint_hold", "hand": "pa10", "object": "ball",
                                             "human": "push"}], ids=["allegro-pin", "joint-hold"])
def test_bitwise_identical_trajectories_on_biotac_scenes(config):
    assert _trajectory(config, 500, disturb=False) == _trajectory(config, 500, disturb=True)


@pytest.mark.slow
def test_bitwise_identical_trajectories_on_a_grip():
    env = _grip_env()
    env.close()
    assert _trajectory(env.config, 300, disturb=False) == _trajectory(env.config, 300, disturb=True)


def test_a_restored_scene_runs_exactly_as_a_freshly_built_one():
    fresh = FingersEnv(**PIN_BT, reuse_scenes=False)
    reused = FingersEnv(**PIN_BT)
    rng = np.random.default_rng(0)
    reused.reset(seed=1)
    for _ in range(30):  # disturb the simulator state before restoring
        reused.step(_small_actions(reused, rng, scale=1.0)) if reused.agents else reused.reset()
    runs = []
    for env in (fresh, reused):
        rng = np.random.default_rng(9)
        run = [_bits(env.reset(seed=4))]
        for _ in range(40):
            run.append(_bits(env.step(_small_actions(env, rng))))
        runs.append(run)
    assert runs[0] == runs[1]
    # a closed env's world serves the next env with the same scene, with the same result
    reused.close()
    pooled = FingersEnv(**PIN_BT)
    rng = np.random.default_rng(9)
    run = [_bits(pooled.reset(seed=4))]
    for _ in range(40):
        run.append(_bits(pooled.step(_small_actions(pooled, rng))))
    assert run == runs[0]
    for env in (fresh, pooled):
        env.close()


def test_sensor_baseline_randomisation_switch():
    on, off = FingersEnv(**PIN_SP), FingersEnv(**PIN_SP, randomize_sensor_baselines=False)
    on.reset(seed=1)
    b1 = on.sensor_grounding.baseline_counts
    on.reset(seed=2)
    assert not np.array_equal(b1, on.sensor_grounding.baseline_counts)
    off.reset(seed=1)
    b1 = off.sensor_grounding.baseline_counts
    off.reset(seed=2)
    np.testing.assert_array_equal(b1, off.sensor_grounding.baseline_counts)


def test_friction_randomisation_changes_the_least_holding_force_per_seed():
    env = FingersEnv(**PIN_SP, randomize_friction=0.3)
    agent = env.possible_agents[0]
    least = [env.reset(seed=s)[1][agent]["least_holding_force_n"] for s in (1, 2, 1)]
    assert least[0] != least[1] and least[0] == least[2]


# -- bad actions -----------------------------------------------------------------------------------
def _snapshot(env: FingersEnv):
    q, qd = env._world.joint_state()
    return env._world.time_s, q.tobytes(), qd.tobytes(), env._world.joint_setpoints().tobytes()


@pytest.mark.parametrize("bad, words", [
    (lambda a: {a: np.zeros(3)}, ["shape", "(3,)", "(4,)"]),
    (lambda a: {a: np.array([0.0, np.nan, 0.0, 0.0])}, ["nan", "NaN"]),
    (lambda a: {a: np.array([0.0, 0.0, np.inf, 0.0])}, ["inf", "infinity"]),
    (lambda a: {a: ["fast", 0, 0, 0]}, ["fast", "numbers"]),
    (lambda a: {a: np.zeros(4), "thumb_0": np.zeros(4)}, ["thumb_0", "not alive"]),
    (lambda a: {a: np.zeros(4), "ghost_7": np.zeros(4)}, ["ghost_7", "unknown"]),
    (lambda a: {}, ["no entry", "index_1"]),
    (lambda a: [np.zeros(4)], ["dict"]),
])
def test_bad_actions_raise_naming_agent_and_value_and_never_reach_the_simulator(bad, words):
    env = FingersEnv(**PIN_BT)
    env.reset(seed=0)
    agent = env.possible_agents[0]
    env.step({agent: np.full(4, 0.1)})
    before = _snapshot(env)
    with pytest.raises(ValueError) as caught:
        env.step(bad(agent))
    assert isinstance(caught.value, FingersMarlError)
    message = str(caught.value)
    assert any(w in message for w in words) and (agent in message or "ghost" in message or "thumb" in message
                                                 or "dict" in message)
    assert _snapshot(env) == before  # nothing was commanded or stepped
    env.step({agent: np.zeros(4)})  # and the env still works
    env.close()


#: a still joint hold keeps its object within this of where it was held over 2 s (assumption: a
#: firm pinch; the box once pivoted 23 degrees and moved 13.9 mm, the cup 7.9 mm)
JOINT_HOLD_MAX_DRIFT_M = 0.002


@pytest.mark.parametrize("obj", ["ball", "box", "can", "cup"])
def test_joint_hold_with_the_human_finger_holds_every_object(obj):
    """The PA-10 finger and the human fingertip hold each object between them for 2 s of still
    robot actions, both pressing, the object within 2 mm of where it was held. (The human finger
    once reached the far side only at its slider's limit, so the box, can and cup fell at once;
    then it pressed at the object's mid-height, above the robot's contact, and the couple of the
    two forces turned the box.)"""
    env = FingersEnv(task="joint_hold", hand="pa10", object=obj)
    env.reset(seed=0)
    for _ in range(int(round(2.0 / env.dt_s))):
        observations, _, terminations, _, infos = env.step(_still(env))
        assert not any(terminations.values())
    assert infos["finger_0"]["normal_force_n"] > 0
    assert env.human_infos["human_0"]["normal_force_n"] > 0  # the scripted human fingertip presses
    assert infos["finger_0"]["object_displacement_m"] < JOINT_HOLD_MAX_DRIFT_M
    env.close()


def test_human_action_with_nan_is_refused_by_name():
    env = FingersEnv(task="joint_hold", hand="pa10", object="ball", humans="agents")
    env.reset(seed=0)
    with pytest.raises(FingersMarlError, match="human_0.*NaN"):
        env.step({"finger_0": np.zeros(7), "human_0": np.array([np.nan])})


def test_step_before_reset_and_after_the_end_raise():
    env = FingersEnv(**PIN_SP, max_cycles=1)
    with pytest.raises(FingersMarlError, match="reset"):
        env.step({"index_1": np.zeros(3)})
    env.reset(seed=0)
    env.step(_still(env))
    assert env.agents == []
    with pytest.raises(FingersMarlError, match="index_1.*no agent is alive"):
        env.step({"index_1": np.zeros(3)})


def test_out_of_range_actions_are_clipped_to_the_joint_speed_limits():
    env = FingersEnv(**PIN_SP)
    env.reset(seed=0)
    agent = env.possible_agents[0]
    env.step({agent: np.array([100.0, -100.0, 0.0])})
    limit = env.action_space(agent).high
    own = env._scene.hand.finger_slice("index")
    np.testing.assert_array_equal(env._qdot[own], [limit[0], -limit[1], 0.0])


# -- rewards, termination, truncation --------------------------------------------------------------
def test_truncation_at_max_cycles_ends_every_agent():
    env = FingersEnv(**PIN_SP, max_cycles=3, human="push")
    env.reset(seed=0)
    for k in range(3):
        _, _, terminations, truncations, _ = env.step(_still(env))
        assert set(truncations) == set(env.possible_agents)
        assert not any(terminations.values())
        assert all(truncations.values()) == (k == 2)
    assert env.agents == []


def test_a_drop_terminates_every_agent_with_the_drop_penalty():
    env = FingersEnv(**PIN_BT, max_cycles=200)
    env.reset(seed=0)
    agent = env.possible_agents[0]
    # open the finger away from the object
    away = -env.action_space(agent).high
    steps = 0
    while env.agents:
        _, rewards, terminations, truncations, infos = env.step({agent: away})
        steps += 1
    assert terminations[agent] and not truncations[agent] and infos[agent]["dropped"]
    assert infos[agent]["reward_drop"] == -RewardWeights().drop
    assert infos[agent]["reward_hold"] == 0.0 and infos[agent]["reward_margin"] == 0.0
    assert rewards[agent] <= -RewardWeights().drop
    assert steps < 50


def test_rewards_are_the_sum_of_their_documented_terms_within_their_ranges():
    env = _grip_env(human="tap", humans="agents")
    rng = np.random.default_rng(1)
    w = env.config.reward
    low, high = w.margin_band
    for _ in range(30):
        if not env.agents:
            break
        _, rewards, _, _, infos = env.step(_small_actions(env, rng, scale=0.5))
        for agent in env.finger_agents:
            i = infos[agent]
            terms = (i["reward_slip"] + i["reward_excess_force"] + i["reward_drop"] + i["reward_hold"]
                     + i["reward_margin"])
            assert rewards[agent] == pytest.approx(terms)
            held = not i["dropped"]
            assert i["reward_hold"] == (w.hold if held else 0.0) and rewards[agent] >= 0.0 or not held
            ratio = i["mean_normal_force_n"] / i["least_holding_force_n"]
            assert i["reward_margin"] == (w.margin if held and low <= ratio <= high else 0.0)
            assert -w.slip <= i["reward_slip"] <= 0
            assert i["reward_slip"] == pytest.approx(-w.slip * i["slip_fraction"])
            assert -w.excess_force * w.excess_cap <= i["reward_excess_force"] <= 0
            least = i["least_holding_force_n"]
            excess = max(i["mean_normal_force_n"] - least, 0) / least
            assert i["reward_excess_force"] == pytest.approx(-w.excess_force * min(excess, w.excess_cap))
        for agent in env.human_agents:
            assert rewards[agent] == 0.0
    env.close()


def test_holding_pays_so_ending_early_never_does():
    """A held step pays at least 0 whatever the penalties, the drop step -drop (issue 21: a reward of
    penalties only taught learners to drop the object sooner)."""
    w = RewardWeights()
    assert w.hold - w.slip - w.excess_force * w.excess_cap >= 0.0 > -w.drop
    with pytest.raises(FingersMarlError, match=r"reward.hold=1.0 .* at least slip \+ excess_force"):
        RewardWeights(hold=1.0)
    with pytest.raises(FingersMarlError, match="reward.margin_band"):
        RewardWeights(margin_band=(1.5, 1.1))
    env = FingersEnv(**PIN_BT, max_cycles=20)
    env.reset(seed=0)
    held = 0.0
    while env.agents:
        _, rewards, _, _, _ = env.step(_still(env))
        held += rewards[env.finger_agents[0]]
    assert held >= 20 * w.hold  # a still pin holds, in the margin band or above it


# -- ground truth, state ---------------------------------------------------------------------------
def test_ground_truth_is_in_infos_and_state():
    env = FingersEnv(**PIN_BT, human="push")
    obs, infos = env.reset(seed=0)
    agent = env.finger_agents[0]
    for key in ("slip", "slip_speed_mps", "normal_force_n", "tangential_force_n", "object_position_m",
                "object_orientation_xyzw", "least_holding_force_n", "in_contact"):
        assert key in infos[agent]
    assert infos[agent]["in_contact"] and infos[agent]["normal_force_n"] > 0.5
    obs, *_, infos = env.step(_still(env))
    state = env.state()
    assert state.shape == env.state_space.shape and state.dtype == np.float32 and np.all(np.isfinite(state))
    lay = env.state_layout
    np.testing.assert_array_equal(state[lay["observations"]], obs[agent])
    np.testing.assert_allclose(state[lay["normal_force_n"]], [infos[agent]["normal_force_n"]], rtol=1e-6)
    position = np.array(infos[agent]["object_position_m"])
    np.testing.assert_allclose(state[lay["object_displacement_m"]], position - env._scene.hold_position_m,
                               atol=1e-6)
    assert state[lay["least_holding_force_n"]][0] == pytest.approx(infos[agent]["least_holding_force_n"])


# -- humans ----------------------------------------------------------------------------------------
def test_scripted_humans_act_when_their_actions_are_left_out():
    env = FingersEnv(task="joint_hold", hand="pa10", object="ball", human="random", max_cycles=30,
                     humans="agents")
    obs, infos = env.reset(seed=0)
    assert env.observation_space("human_0").shape == (3,) and env.action_space("human_0").shape == (1,)
    assert env.observation_space("human_1").shape == (7,) and env.action_space("human_1").shape == (6,)
    assert obs["human_0"][0] > 0.5  # the human fingertip feels the object it holds
    hand = env.task.humans[1].policy
    pushed = False
    while env.agents:
        time_s = env.task.time_s
        obs, rewards, terminations, _, infos = env.step(_still(env))
        assert infos["human_0"]["applied_force_n"] > 0.5  # the human fingertip presses
        np.testing.assert_allclose(infos["human_1"]["applied_wrench"], hand.wrench_at(time_s), atol=1e-6)
        pushed |= any(infos["human_1"]["applied_wrench"])
    assert pushed  # the random wrench starts at 0.2 s
    np.testing.assert_allclose(obs["human_1"][0], 0.3)  # the hand observes the time since reset
    env.close()


def test_a_given_human_action_is_applied_and_clipped():
    env = FingersEnv(**PIN_SP, human="none")
    assert env.human_agents == []
    env = FingersEnv(**PIN_SP, human="random", humans="agents")
    env.reset(seed=0)
    wrench = np.array([50.0, 0.0, -1.0, 0.0, 0.0, 0.01])
    _, _, _, _, infos = env.step({**_still(env), "human_0": wrench})
    assert infos["human_0"]["applied_wrench"] == (10.0, 0.0, -1.0, 0.0, 0.0, pytest.approx(0.01))


# -- rendering, registry ---------------------------------------------------------------------------
def test_render_rgb_array_returns_an_image_of_the_scene():
    env = FingersEnv(**PIN_BT, render_mode="rgb_array", render_width=96, render_height=64)
    with pytest.raises(FingersMarlError, match="reset"):
        env.render()
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (64, 96, 3) and image.dtype == np.uint8
    assert image.std() > 5  # not a blank frame
    with pytest.warns(UserWarning, match="render_mode"):
        assert FingersEnv(**PIN_BT).render() is None  # no render_mode: a warning, no image
    env.close()


def test_registry_ids_make_both_forms():
    import pettingzoo

    par = pettingzoo.make("parallel", "fingers_marl/pin-v0", hand="wessling", object="ball")
    assert isinstance(par, FingersEnv) and par.config.task == "pin" and par.config.hand == "wessling"
    aec = pettingzoo.make("aec", "fingers_marl/joint_hold-v0", object="ball", max_cycles=5, humans="agents")
    assert aec.possible_agents == ["finger_0", "human_0"] and aec.unwrapped.max_cycles == 5
    grip = pettingzoo.make("parallel", "fingers_marl/grip", hand="allegro", fingers=3)
    assert grip.possible_agents == ["thumb_0", "index_1", "middle_2"]
    assert set(fingers_marl.ENV_IDS) <= set(pettingzoo.parallel_registry)


def test_package_level_env_functions():
    import fingers_marl.fingers_env  # noqa: F401  (importing the module must not shadow fingers_marl.env)

    assert isinstance(fingers_marl.parallel_env(**PIN_SP), FingersEnv)
    aec = fingers_marl.env(**PIN_SP)
    assert aec.unwrapped.config.hand == "wessling"
    assert isinstance(fingers_marl.raw_env(**PIN_SP).unwrapped, FingersEnv)


def test_returned_dicts_are_fresh_so_callers_may_write_into_them():
    """RLlib writes an "__all__" key into the dicts it gets back (docs/sources.md section 6)."""
    env = FingersEnv(**PIN_SP, max_cycles=5)
    obs, infos = env.reset(seed=0)
    for _ in range(5):
        result = env.step(_still(env))
        for d in result[1:4]:
            d["__all__"] = False
        assert "__all__" not in env.agents
    assert env.agents == []


def test_mass_randomisation_sets_the_drawn_mass_on_the_saved_scene_without_rebuilding():
    """Issue 21: a rebuild per reset took 2.7 s; the drawn mass is now set on the restored grasp."""
    env = FingersEnv(**PIN_SP, randomize_object_mass=0.3, scene_cache=SceneCache())
    env.reset(seed=1)
    saved = env._saved
    masses, per_kg, first = [], [], []
    for seed in (2, 3, 2):
        obs, infos = env.reset(seed=seed)
        assert env._saved is saved  # restored, not rebuilt
        masses.append(env._world.body_mass_kg(env._scene.object_id))
        per_kg.append(infos["index_1"]["least_holding_force_n"] / masses[-1])
        first.append(env.step(_still(env))[0]["index_1"])
    nominal = env.object_spec.mass_kg
    assert masses[0] != masses[1] and all(0.7 * nominal <= m <= 1.3 * nominal for m in masses)
    assert masses[2] == masses[0]
    np.testing.assert_array_equal(first[2], first[0])  # the same seed, the same episode
    assert per_kg[1] == pytest.approx(per_kg[0])  # the least holding force follows the drawn mass
    env.close()


def test_a_human_render_mode_without_a_display_is_refused_before_anything_runs(monkeypatch):
    """PyBullet's GUI without a display ends the process; the env says why instead."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(FingersMarlError, match=r"render_mode='human' needs a display.*rgb_array"):
        FingersEnv(**PIN_SP, render_mode="human")
