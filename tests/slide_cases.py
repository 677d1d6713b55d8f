"""Hand-made results rows for the slide at equal or lower force (tests/test_reproduce_slide.py and
the report's page, tests/test_report.py)."""

from __future__ import annotations


def trial(controller: str, seed: int, force_n: tuple, slide_mm: tuple, *, grip: float = 1.3,
          human: str = "push", success: bool | None = True, episode_force_n: tuple | None = None) -> dict:
    """One Wessling 2-finger box trial (None success: not built) at start grip ``grip``: ``force_n``
    its fingers' settled forces, ``episode_force_n`` their means over the episode (None: a row of a
    sweep before session 24, which kept the settled force only)."""
    name = f"grip/wessling/2/box/{human}/{controller}/{seed}"
    out = {"key": f"{name}@{grip}", "name": name, "task": "grip", "hand": "wessling", "n_fingers": 2,
           "object_name": "box", "human": human, "seed": seed, "controller": controller, "seconds": 2.0,
           "initial_force_ratio": grip, "success": success, "status": "done"}
    if success is None:
        return {**out, "status": "not_built", "error": "the grasp did not close"}
    row = {**out, "dropped_at_s": None if success else 1.0, "safety_margin": [2.0, 2.0],
           "settled_normal_force_n": list(force_n), "slip_distance_mm": list(slide_mm),
           "reaction_latency_ms": [[], []]}
    return row if episode_force_n is None else {**row, "mean_normal_force_n": list(episode_force_n)}


def laws() -> list[dict]:
    """slip: forces 3, 5 and 2, 6 (mean 4 N), slides 1, 2, 3, 4 (median 2.5 mm); release: mean 3 N,
    median 1 mm."""
    return [trial("slip", 0, (3.0, 5.0), (1.0, 2.0)), trial("slip", 1, (2.0, 6.0), (3.0, 4.0)),
            trial("release", 0, (3.0, 3.0), (1.0, 1.0)), trial("release", 1, (3.0, 3.0), (1.0, 1.0))]
