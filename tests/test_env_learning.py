"""What a learning client needs (issue 21): every finger agent of a hand with the same spaces, a
normalised form with the raw values in the infos, the same number of decisions per second on every
hand, and scripted humans that stay part of the environment."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import FingersEnv

PIN_SP = {"task": "pin", "hand": "wessling", "object": "box"}


def test_every_finger_agent_of_a_hand_has_the_same_spaces_the_allegro_thumb_included():
    env = FingersEnv(task="grip", hand="allegro", fingers=["thumb", "index"], object="box")
    thumb, index = env.finger_agents
    assert env.observation_space(thumb) == env.observation_space(index)
    assert env.action_space(thumb) == env.action_space(index)
    lay = env.layout
    # the envelope of the hand's joints: the thumb's j0 (0.263..1.396 rad) and the index's (-0.47..0.47)
    np.testing.assert_allclose(env.observation_space(thumb).low[lay.joint_positions][0], -0.47, atol=1e-6)
    np.testing.assert_allclose(env.observation_space(thumb).high[lay.joint_positions][0], 1.396, atol=1e-6)
    assert FingersEnv(task="pin", hand="allegro", fingers=["thumb"]).observation_space("thumb_0") == \
        env.observation_space(thumb)  # the same space whichever fingers are active


def test_normalised_observations_and_actions_map_each_fingers_own_bounds():
    env = FingersEnv(**PIN_SP, normalize=True, max_cycles=5)
    agent = env.finger_agents[0]
    space = env.observation_space(agent)
    assert (space.low == -1).all() and (space.high == 1).all() and (env.action_space(agent).high == 1).all()
    observations, infos = env.reset(seed=0)
    obs = observations[agent]
    joints = env.hand_spec.finger("index").actuated_joints
    low, high = np.array([j.lower_rad for j in joints]), np.array([j.upper_rad for j in joints])
    lay = env.layout
    raw = np.array(infos[agent]["joint_positions_rad"])
    np.testing.assert_allclose(obs[lay.joint_positions], 2 * (raw - low) / (high - low) - 1, atol=1e-6)
    observations, _, _, _, infos = env.step({agent: np.array([2.0, 0.0, -1.0])})  # 2 clips to 1
    obs = observations[agent]
    assert space.contains(obs)
    speed = np.array([j.max_velocity_rad_s for j in joints])
    np.testing.assert_allclose(env._qdot[env._joint_index[0]], [speed[0], 0.0, -speed[2]])
    np.testing.assert_allclose(obs[lay.joint_velocities] * speed, infos[agent]["joint_velocities_rad_s"],
                               rtol=1e-5, atol=1e-6)
    env.close()


def test_a_control_rate_gives_every_hand_the_same_decisions_per_episode():
    allegro = FingersEnv(task="pin", hand="allegro", control_rate_hz=100)
    wessling = FingersEnv(**PIN_SP, control_rate_hz=100)
    assert allegro.max_cycles == wessling.max_cycles == 500 and allegro.dt_s == wessling.dt_s == 0.01
    assert FingersEnv(**PIN_SP).max_cycles == 5000  # one BioTac SP frame (1 ms) per step
    with pytest.raises(FingersMarlError, match="control_rate_hz=300 .* whole steps"):
        FingersEnv(**PIN_SP, control_rate_hz=300)
    with pytest.raises(FingersMarlError, match="not allowed together"):
        FingersEnv(**PIN_SP, control_rate_hz=100, physics_steps_per_step=5)


def test_scripted_humans_are_part_of_the_environment_by_default():
    """Clients send every agent's action; a human agent driven by a random or learning client threw
    the object in a few steps. By default the humans are scripted and not agents."""
    env = FingersEnv(**PIN_SP, human="push", max_cycles=3)
    assert env.possible_agents == env.finger_agents and env.human_agents == []
    _, infos = env.reset(seed=0)
    assert set(infos) == set(env.finger_agents)
    assert env.human_infos["human_0"]["schedule"]  # what the scripted hand drew, outside the agents
    with pytest.raises(FingersMarlError, match="unknown agent 'human_0'"):
        env.step({env.finger_agents[0]: np.zeros(3), "human_0": np.zeros(6)})
    with pytest.raises(FingersMarlError, match="humans='robots' is not allowed"):
        FingersEnv(**PIN_SP, humans="robots")
    env.close()


def test_supersuit_vectorises_one_shared_policy_without_a_padding_wrapper():
    supersuit = pytest.importorskip("supersuit")
    env = FingersEnv(task="grip", hand="allegro", fingers=["thumb", "index"], object="box", normalize=True,
                     human="tap")
    vec = supersuit.pettingzoo_env_to_vec_env_v1(env)  # refuses agents whose spaces differ
    assert vec.num_envs == 2 and vec.observation_space == env.observation_space("thumb_0")
