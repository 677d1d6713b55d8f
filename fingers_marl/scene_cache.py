"""Built scenes kept for reuse: closing a grasp takes simulated seconds, restoring it milliseconds.

An env saves its freshly built scene as a :class:`SavedScene` (the world and a snapshot of it) and
restores it at later resets of the same scene. When it closes, it parks the world in a
:class:`SceneCache`, where the next env of the same scene takes it instead of building. Restoring is
bitwise the same as a fresh build (``World.snapshot``). Envs share :data:`DEFAULT_SCENE_CACHE` unless
given their own.

The worlds are this process's PyBullet clients, so a copy or pickle of a cache (SuperSuit's vector
envs copy the env with cloudpickle) carries none of them: the shared cache stays the one cache of
the process it is loaded in, any other comes out empty. Copies that shared parked worlds would take
the same client and step one simulation between them (issue 21: a copied env's trajectory differed
from a fresh build's from its first step).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from fingers_marl.errors import check_positive
from fingers_marl.scenes.scene import Scene
from fingers_marl.world import World, WorldSnapshot

#: idle worlds kept at most (each holds a PyBullet client: a few MB)
DEFAULT_MAX_IDLE_WORLDS = 8


@dataclass
class SavedScene:
    """A built scene in its world and a snapshot of the world right after the build."""

    key: tuple
    world: World
    scene: Scene
    snapshot: WorldSnapshot = field(init=False)
    parked_at: int = 0

    def __post_init__(self) -> None:
        self.snapshot = self.world.snapshot()

    def restore(self) -> Scene:
        self.world.restore(self.snapshot)
        return self.scene


class SceneCache:
    """Idle worlds of closed envs by scene key (each world serves one env at a time); the longest
    idle is closed when more than ``max_idle_worlds`` wait."""

    def __init__(self, max_idle_worlds: int = DEFAULT_MAX_IDLE_WORLDS) -> None:
        check_positive("max_idle_worlds", max_idle_worlds)
        self.max_idle_worlds = max_idle_worlds
        self._idle: dict[tuple, list[SavedScene]] = {}
        self._clock = itertools.count()

    def __len__(self) -> int:
        return sum(len(queue) for queue in self._idle.values())

    def park(self, saved: SavedScene) -> None:
        saved.parked_at = next(self._clock)
        self._idle.setdefault(saved.key, []).append(saved)
        if len(self) > self.max_idle_worlds:
            oldest = min((q for q in self._idle.values() if q), key=lambda q: q[0].parked_at)
            oldest.pop(0).world.close()

    def take(self, key: tuple) -> SavedScene | None:
        """An idle saved scene of ``key``, now the caller's, or None."""
        queue = self._idle.get(key)
        return queue.pop() if queue else None

    def __reduce__(self) -> tuple:
        if self is DEFAULT_SCENE_CACHE:
            return (_default_scene_cache, ())
        return (SceneCache, (self.max_idle_worlds,))

    def clear(self) -> None:
        """Close every idle world."""
        for queue in self._idle.values():
            for saved in queue:
                saved.world.close()
        self._idle.clear()


#: the cache envs share by default (one per process)
DEFAULT_SCENE_CACHE = SceneCache()


def _default_scene_cache() -> SceneCache:
    """The shared cache of the process that unpickles (see the module docstring)."""
    return DEFAULT_SCENE_CACHE
