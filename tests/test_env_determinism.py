"""The same seed and actions give the same trajectory whatever scenes the process built, parked or
copied before (issue 21).

The cause found for issue 21: a copy of an env (``copy.deepcopy``, pickle, or the cloudpickle copies
SuperSuit's vector envs make) carried its world, or the worlds parked in its scene cache, so several
envs stepped one PyBullet client and a copy's run left the fresh build's from its first step (the
joints, then the frames). Copies now start without a world (``FingersEnv.__getstate__``) and a World
refuses to be copied. Restoring a parked scene was bitwise a fresh build already; this checks both,
on every task, with humans, after other episodes (drops included) and other scenes parked.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Iterator

import numpy as np
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import FingersEnv
from fingers_marl.scene_cache import SceneCache

STEPS = 12
#: every task (a one-finger grip is the pin's scene), each with a human hand, and the human finger
CASES = {
    "pin": {"task": "pin", "hand": "allegro", "object": "box", "human": "tap"},
    "grip-1": {"task": "grip", "hand": "wessling", "fingers": 1, "object": "cup", "human": "random"},
    "grip-2": {"task": "grip", "hand": "allegro", "fingers": 2, "object": "box", "human": "random",
               "humans": "agents"},
    "joint_hold": {"task": "joint_hold", "hand": "pa10", "object": "box", "human": "push",
                   "humans": "agents"},
}
#: another scene, parked in the same cache first (so scenes are parked and taken in other orders)
OTHER = {"task": "pin", "hand": "wessling", "object": "ball"}


def _steps(env: FingersEnv, seed: int, action_seed: int, scale: float) -> Iterator[list[np.ndarray]]:
    """An episode under seeded random actions (every agent's, humans' included when they are agents),
    step by step: the observations, rewards and object displacements of each."""
    observations, infos = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    yield [observations[a] for a in env.possible_agents]
    for _ in range(STEPS):
        if not env.agents:
            return
        actions = {a: scale * rng.uniform(env.action_space(a).low, env.action_space(a).high)
                   for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        yield [x for a in env.possible_agents
               for x in (observations[a], np.array([rewards[a], infos[a]["object_displacement_m"]]))]


def _run(env: FingersEnv, seed: int, action_seed: int, scale: float) -> list[np.ndarray]:
    return [x for step in _steps(env, seed, action_seed, scale) for x in step]


def _lockstep(envs: list[FingersEnv], seed: int, action_seed: int, scale: float) -> list[list[np.ndarray]]:
    """The same episode on several envs at once, a step of each in turn (as a vector env steps them)."""
    runs: list[list[np.ndarray]] = [[] for _ in envs]
    for steps in zip(*(_steps(env, seed, action_seed, scale) for env in envs), strict=True):
        for run, step in zip(runs, steps, strict=True):
            run += step
    return runs


def _same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", list(CASES))
def test_parked_reused_and_copied_scenes_replay_a_fresh_build(name):
    config = {**CASES[name], "max_cycles": 40}
    fresh_env = FingersEnv(**config, scene_cache=SceneCache(), reuse_scenes=False)
    fresh = _run(fresh_env, 42, 7, 0.2)
    fresh_env.close()

    cache = SceneCache()
    other = FingersEnv(**OTHER, scene_cache=cache)
    other.reset(seed=3)
    first = FingersEnv(**config, scene_cache=cache)
    _run(first, 5, 9, 1.0)  # full-speed random actions: the object is thrown or dropped
    _run(first, 6, 10, 1.0)
    first.close()  # parks its world beside the other scene's
    other.close()
    reused = FingersEnv(**config, scene_cache=cache)
    assert _same(_run(reused, 42, 7, 0.2), fresh)  # on the parked world
    assert reused._saved is not None
    twins = [reused, copy.deepcopy(reused), pickle.loads(pickle.dumps(reused))]
    runs = _lockstep(twins, 42, 7, 0.2)  # all alive at once, stepped in turn
    assert [_same(run, fresh) for run in runs] == [True] * 3
    assert len({twin._world.client_id for twin in twins}) == 3  # each its own simulation
    for env in twins:
        env.close()
    cache.clear()


def test_a_world_cannot_be_copied_and_a_copied_cache_is_empty():
    """A copy of a world would step the same PyBullet client as the original."""
    cache = SceneCache()
    env = FingersEnv(**OTHER, scene_cache=cache)
    env.reset(seed=0)
    with pytest.raises(FingersMarlError, match="World cannot be copied or pickled"):
        copy.deepcopy(env._world)
    env.close()
    assert len(cache) == 1
    assert len(copy.deepcopy(cache)) == 0 and len(pickle.loads(pickle.dumps(cache))) == 0
    shared = FingersEnv(**OTHER)
    assert pickle.loads(pickle.dumps(shared)).scene_cache is shared.scene_cache  # the process's own
    cache.clear()
