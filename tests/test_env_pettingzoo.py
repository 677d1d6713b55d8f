"""PettingZoo's own tests on every task, hand, finger count and object the configuration allows.

Sampled actions come from seeded action spaces, so every run takes the same path.

parallel_api_test, api_test on the AEC form, seed_test, max_cycles_test and render_test (rgb_array
only: render_test asks for render_mode="human" first, which a headless machine cannot open, so its
env_fn here always builds rgb_array envs that list only that mode; docs/sources.md section 6).

A grip the planner has no grasp for is refused when the env is made, and its case checks that
refusal. A configuration whose scene does not build (its fingers fail to close), or whose object
falls out of a still hand within max_cycles_test's 4 steps, is skipped with the builder's message
(none is, today); each scene is tried once per session. Multi-finger grips are marked slow (seconds
per build).
"""

from __future__ import annotations

import functools
import types
import warnings

import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test, seed_test
from scene_cases import IMPOSSIBLE

import fingers_marl
from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import EnvConfig, FingersEnv
from fingers_marl.spec.hands import HANDS
from fingers_marl.spec.objects import OBJECTS

CYCLES = 6  # steps per PettingZoo test: enough to cross resets and terminations, cheap on BioTac scenes


def _all_configs() -> list[dict]:
    configs = []
    for obj in OBJECTS:
        for hand in HANDS:
            configs.append({"task": "pin", "hand": hand, "fingers": 1, "object": obj})
            configs.append({"task": "grip", "hand": hand, "fingers": 1, "object": obj})
        configs.append({"task": "joint_hold", "hand": "pa10", "fingers": 1, "object": obj})
        for hand, counts in (("allegro", (2, 3, 4)), ("wessling", (2, 3, 4, 5))):
            for n in counts:
                configs.append({"task": "grip", "hand": hand, "fingers": n, "object": obj})
    return configs


def _id(config: dict) -> str:
    return f"{config['task']}-{config['hand']}-{config['fingers']}-{config['object']}"


def _param(config: dict):
    slow = config["task"] == "grip" and config["fingers"] > 1
    return pytest.param(config, id=_id(config), marks=[pytest.mark.slow] if slow else [])


#: grips the planner finds no grasp for: the env refuses them when made (the scene conformance test,
#: tests/test_grasps.py, checks that they stay impossible and that every other scene builds and holds)
UNPLANNABLE_GRIPS = {(case.hand, case.count, case.obj) for case in IMPOSSIBLE}


class _Closing:
    """Makes envs for a PettingZoo test and closes them afterwards (their worlds serve the next test)."""

    def __init__(self, config: dict) -> None:
        self.config, self.made = config, []

    def parallel_env(self, **overrides):
        return self._made(fingers_marl.parallel_env(**{**self.config, **overrides}))

    def env(self, **overrides):
        return self._made(fingers_marl.env(**{**self.config, **overrides}))

    def _made(self, e):
        for i, agent in enumerate(e.possible_agents):  # sampled actions are reproducible
            e.action_space(agent).seed(1000 + i)
        self.made.append(e)
        return e

    def rgb_env(self, render_mode=None):
        e = self.env(render_mode="rgb_array", render_width=64, render_height=48)
        e.metadata = {**e.metadata, "render_modes": ["rgb_array"]}
        return e

    def close(self) -> None:
        for e in self.made:
            e.close()
        self.made.clear()


@pytest.mark.parametrize("config", [_param(c) for c in _all_configs()])
def test_pettingzoo_suite(config):
    if (config["hand"], config["fingers"], config["object"]) in UNPLANNABLE_GRIPS:
        with pytest.raises(FingersMarlError, match="no collision-free grasp"):
            FingersEnv(**config)
        return  # the configuration is refused when the env is made, so there is nothing to test
    maker = _Closing(config)
    with warnings.catch_warnings():
        # api_test's style hints that do not apply: heterogeneous human agents have other spaces,
        # and a human hand's observation at reset (t = 0, no wrench yet) is all zeros
        warnings.filterwarnings(
            "ignore", message=".*different (shapes|observation space sizes|action space sizes|number of).*")
        warnings.filterwarnings("ignore", message="Observation numpy array is all zeros")
        try:
            parallel_api_test(maker.parallel_env(), num_cycles=CYCLES)
            maker.close()
            api_test(maker.env(), num_cycles=CYCLES)
            maker.close()
            seed_test(maker.env, num_cycles=CYCLES)
            maker.close()
            # max_cycles_test wants the episode to reach its 4 steps under random actions; a PA-10 arm
            # at full random speed throws the object 20 mm within 30-40 ms, a legitimate drop, so
            # this test alone runs with the drop rule out of reach (it checks truncation only)
            no_drop = {"drop_distance_m": 10.0, "release_grace_s": 10.0}
            max_cycles_test(types.SimpleNamespace(
                parallel_env=functools.partial(maker.parallel_env, **no_drop),
                env=functools.partial(maker.env, **no_drop)))
            maker.close()
            render_test(maker.rgb_env)
        finally:
            maker.close()


def test_api_test_emits_no_warning_on_a_homogeneous_env():
    """Names match <descriptor>_<number>, spaces are bounded Boxes, observations are not all zero."""
    maker = _Closing({"task": "pin", "hand": "allegro", "object": "box"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(maker.env(), num_cycles=CYCLES)
        parallel_api_test(maker.parallel_env(), num_cycles=CYCLES)
    maker.close()
    messages = [str(w.message) for w in caught if "pybullet" not in str(w.message)]
    assert messages == []


def test_max_cycles_test_accepts_the_package_itself():
    """fingers_marl has module-level parallel_env and env, as PettingZoo's env modules do (the
    defaults are the Allegro pin of the box), also with a config object."""
    max_cycles_test(fingers_marl)
    config = EnvConfig(task="pin", hand="wessling", object="ball")
    max_cycles_test(types.SimpleNamespace(parallel_env=functools.partial(fingers_marl.parallel_env, config),
                                          env=functools.partial(fingers_marl.env, config)))
