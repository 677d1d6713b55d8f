"""fingers-marl: decentralised tactile grip control, every finger a PettingZoo agent with its own BioTac.

``parallel_env(**config)`` is the PettingZoo ParallelEnv, ``env(**config)`` its AEC form
(``parallel_to_aec`` plus PettingZoo's order enforcing), ``raw_env(**config)`` the AEC form without
wrappers; ``EnvConfig`` lists the configuration (documentation: :mod:`fingers_marl.fingers_env`). Importing
this package registers the ids of :data:`ENV_IDS` with PettingZoo's registry::

    import fingers_marl, pettingzoo
    env = pettingzoo.make("parallel", "fingers_marl/grip-v0", hand="allegro", fingers=3, object="ball")

The simulator (PyBullet) is imported only when an environment is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fingers_marl.fingers_env import EnvConfig, FingersEnv

__all__ = ["ENV_IDS", "EnvConfig", "FingersEnv", "env", "parallel_env", "raw_env"]

#: registry id -> default configuration (keywords given to ``make`` override them)
ENV_IDS: dict[str, dict[str, Any]] = {
    "fingers_marl/fingers-v0": {},
    "fingers_marl/pin-v0": {"task": "pin"},
    "fingers_marl/grip-v0": {"task": "grip"},
    "fingers_marl/joint_hold-v0": {"task": "joint_hold", "hand": "pa10"},
}


def parallel_env(config: EnvConfig | None = None, **overrides: Any) -> FingersEnv:
    """The PettingZoo ParallelEnv of :mod:`fingers_marl.fingers_env`."""
    from fingers_marl.fingers_env import parallel_env as make

    return make(config, **overrides)


def env(config: EnvConfig | None = None, **overrides: Any):
    """The AEC form (``parallel_to_aec`` and PettingZoo's OrderEnforcingWrapper)."""
    from fingers_marl.fingers_env import env as make

    return make(config, **overrides)


def raw_env(config: EnvConfig | None = None, **overrides: Any):
    """The AEC form without wrappers: ``parallel_to_aec(parallel_env(...))``."""
    from fingers_marl.fingers_env import raw_env as make

    return make(config, **overrides)


def __getattr__(name: str) -> Any:
    if name in ("EnvConfig", "FingersEnv"):
        from fingers_marl import fingers_env as module

        return getattr(module, name)
    raise AttributeError(f"module 'fingers_marl' has no attribute {name!r}")


def _register() -> None:
    try:
        from pettingzoo import aec_registry, parallel_registry, register
    except ImportError:  # PettingZoo before 1.27 has no registry: make the envs directly
        return
    for env_id, defaults in ENV_IDS.items():
        if env_id not in parallel_registry:
            register("parallel", env_id, entry_point="fingers_marl.fingers_env:parallel_env",
                     kwargs=dict(defaults))
        if env_id not in aec_registry:
            register("aec", env_id, entry_point="fingers_marl.fingers_env:env", kwargs=dict(defaults))


_register()
