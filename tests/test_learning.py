"""The residual finger policy (fingers_marl.learning): it starts as the law, its correction is bounded,
its env gives every finger the same spaces, and its network file holds arrays only."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.stabilize import TrialSpec, run_trial
from fingers_marl.fingers_env import REWARD_TERMS
from fingers_marl.learning import (
    MAX_CORRECTION_MPS,
    LoadMarginReward,
    PolicyWeights,
    ResidualEnv,
    ResidualFinger,
    load_policy,
    residual_fingers,
)
from fingers_marl.scenes.builders import GraspSettings

GRIP = {"task": "grip", "hand": "allegro", "fingers": 2, "object": "box", "human": "push",
        "grasp": GraspSettings(initial_force_ratio=1.3, min_initial_force_n=1.0), "control_rate_hz": 100,
        "max_cycles": 40}


@pytest.fixture(scope="module")
def predictor_file(tmp_path_factory):
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    predictor = train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 10})
    return predictor.save(tmp_path_factory.mktemp("model") / "biotac.model"), predictor


def _policy(n_in: int, n_out: int, rng: np.random.Generator, *, zero_output: bool) -> PolicyWeights:
    out = np.zeros((n_out, 8)) if zero_output else rng.normal(0.0, 1.0, (n_out, 8))
    return PolicyWeights(((rng.normal(0.0, 0.3, (8, n_in)), rng.normal(0.0, 0.1, 8)), (out, np.zeros(n_out))))


def test_a_zero_output_layer_is_the_law_on_the_same_trial(predictor_file):
    _, predictor = predictor_file
    spec = TrialSpec("grip", "allegro", 2, "box", "push", seed=1, controller="slip", seconds=1.0,
                     settle_window_s=0.2, initial_force_ratio=1.3, min_initial_force_n=1.0)
    rng = np.random.default_rng(0)

    def residual(env):
        fingers = residual_fingers(env, predictor)
        size = next(iter(fingers.values())).feature_size
        return {a: ResidualFinger(r, _policy(size, 1, rng, zero_output=True)) for a, r in fingers.items()}

    law = run_trial(spec, {"biotac": predictor})
    learned = run_trial(spec, {"biotac": predictor}, make_agents=residual)
    for key in ("success", "steps", "safety_margin", "settled_normal_force_n", "max_displacement_mm"):
        assert learned[key] == law[key], key


def test_the_residual_env_gives_every_finger_the_same_spaces_and_bounds_the_correction(predictor_file):
    path, predictor = predictor_file
    env = ResidualEnv(path, **GRIP)
    observations, infos = env.reset(seed=3)
    agents = env.possible_agents
    first = agents[0]
    assert all(env.observation_space(a) == env.observation_space(first) for a in agents)
    assert all(env.action_space(a) == env.action_space(first) for a in agents)
    for agent in agents:
        assert env.observation_space(agent).contains(observations[agent])
    agent = agents[0]
    raw = env._raw[agent].copy()
    finger = env.fingers[agent]
    finger.act(raw, np.array([5.0]))  # beyond [-1, 1]: clipped to the bound
    assert finger.law.correction_mps == MAX_CORRECTION_MPS
    law_speed = finger.law.law.speed_mps(finger.law.l_value)
    assert finger.law.tip_speed == pytest.approx(MAX_CORRECTION_MPS + law_speed)
    with pytest.raises(FingersMarlError, match="correction has shape"):
        finger.act(raw, np.zeros(4))
    with pytest.raises(FingersMarlError, match="actions lack agents"):
        env.step({agent: np.zeros(1)})
    env.close()


def test_the_residual_env_refuses_a_normalised_or_grounded_inner_env(predictor_file):
    path, _ = predictor_file
    with pytest.raises(FingersMarlError, match="normalize=True"):
        ResidualEnv(path, **GRIP, normalize=True)
    with pytest.raises(FingersMarlError, match="humans='agents'"):
        ResidualEnv(path, **GRIP, humans="agents")


def test_the_load_margin_term_pays_the_band_and_charges_a_press_above_it():
    term = LoadMarginReward()
    low, high = term.band
    assert term.term((low + high) / 2) == term.bonus
    assert term.term(high + 0.5) == pytest.approx(-0.5 * term.over)
    assert term.term(high + 50.0) == -term.most_cost == -term.over * term.over_cap  # up to the cap
    assert term.term(float("inf")) == -term.most_cost
    assert term.term(low - 0.05) == 0.0  # below the band: slip and the drop price it
    with pytest.raises(FingersMarlError, match="load_margin.band"):
        LoadMarginReward(band=(1.5, 1.2))


def test_the_residual_reward_is_the_env_terms_plus_the_load_margin_and_a_held_step_pays(predictor_file):
    path, _ = predictor_file
    env = ResidualEnv(path, **GRIP)
    env.reset(seed=11)  # its push starts at 0.315 s, inside the 40 steps
    weights, term = env.env.config.reward, env.load_margin
    low = weights.hold - weights.slip - term.most_cost
    assert low >= 0.0
    pushed = quiet = 0
    while env.agents:
        _, rewards, _, _, infos = env.step({a: np.zeros(1) for a in env.agents})
        for agent in env.possible_agents:
            info = infos[agent]
            parts = [info[name] for name in REWARD_TERMS] + [info["reward_load_margin"]]
            assert rewards[agent] == pytest.approx(sum(parts))
            if not info["dropped"]:
                assert rewards[agent] >= low
                assert info["reward_load_margin"] == env.load_margin.term(info["load_margin"])
            weight_only = info["mean_normal_force_n"] / info["least_holding_force_n"]
            if any(env.env.human_infos[env._hand]["applied_wrench"]):
                pushed += info["load_margin"] != pytest.approx(weight_only, rel=1e-2)
            else:  # no push: the load is the weight's alone
                quiet += 1
                assert info["load_margin"] == pytest.approx(weight_only, rel=1e-2)
    assert quiet and pushed  # both cases seen
    with pytest.raises(FingersMarlError, match="reward.hold"):
        ResidualEnv(path, **GRIP, load_margin=LoadMarginReward(over=1.0))
    env.close()


def test_a_policy_file_round_trips_and_holds_arrays_only(tmp_path):
    rng = np.random.default_rng(2)
    policy = _policy(53, 4, rng, zero_output=False)
    loaded = load_policy(policy.save(tmp_path / "p.npz"))
    x = rng.uniform(-1.0, 1.0, 53)
    assert np.array_equal(loaded.act(x), policy.act(x))
    assert np.all(np.abs(policy.act(x * 50.0)) <= 1.0)  # the action is clipped to [-1, 1]
    np.savez(tmp_path / "objects.npz", format=np.array([{"code": 1}], dtype=object))
    with pytest.raises(FingersMarlError, match="cannot be read"):
        load_policy(tmp_path / "objects.npz")
    np.savez(tmp_path / "other.npz", w0=np.zeros((2, 2)))
    with pytest.raises(FingersMarlError, match="is not a fingers-marl-mlp-policy-v1 file"):
        load_policy(tmp_path / "other.npz")
    with pytest.raises(FingersMarlError, match="observation has shape"):
        policy.act(np.zeros(5))


def test_the_exported_network_acts_as_stable_baselines3_predicts():
    pytest.importorskip("stable_baselines3")
    import gymnasium
    from stable_baselines3 import PPO

    from fingers_marl.learning import policy_from_sb3

    env = gymnasium.make("Pendulum-v1")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    policy = policy_from_sb3(model)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = rng.uniform(-1.0, 1.0, 3).astype(np.float32)
        assert np.allclose(policy.act(x), np.clip(model.predict(x, deterministic=True)[0], -1, 1), atol=1e-6)
    env.close()
