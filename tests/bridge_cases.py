"""What the bridge tests share: small scenes and a hand served from a thread of the test's process."""

from __future__ import annotations

from contextlib import contextmanager

from fingers_marl.agents.baselines import HoldFinger
from fingers_marl.bridge import BridgeRunner, FingerMap, SimHandDriver, serving_in_thread

PIN = {"task": "pin", "hand": "allegro", "fingers": 1, "object": "box"}
GRIP = {"task": "grip", "hand": "allegro", "fingers": 3, "object": "ball"}
QUICK_TIMEOUT_S = 0.5  # a call to a server that is not there gives up this soon in the tests


@contextmanager
def serving(scene, **options):
    """A simulated hand served from a thread of this process (stopped and closed at the end)."""
    driver = SimHandDriver(**scene)
    try:
        with serving_in_thread(driver, **options) as server:
            yield server
    finally:
        driver.close()


def hold_runner(driver, fingers=None) -> BridgeRunner:
    """``hold`` on ``fingers`` (default all) of one driver, each agent named after its finger."""
    agents = {f: HoldFinger(driver.info.n_joints[f]) for f in fingers or driver.info.fingers}
    return BridgeRunner({"hand": driver}, agents, FingerMap({f: ("hand", f) for f in agents}))
