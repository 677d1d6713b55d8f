"""The hardware bridge: the same finger agents, driving real (or remote, or replayed) fingers.

- :mod:`~fingers_marl.bridge.drivers`: :class:`HandDriver` (one hand, finger by finger: raw frame and
  joint state in, joint velocities out, one exchange per sensor frame), :class:`SimHandDriver` (the
  simulated hand), :class:`ReplayHandDriver` (a logged run played back);
- :mod:`~fingers_marl.bridge.wire`: keys, addresses and the versioned message layout (plain arrays
  and numbers, HMAC-signed; docs/bridge.md);
- :mod:`~fingers_marl.bridge.watchdog`: the hand-side watchdog (:class:`GuardedHand`): a finger with
  no fresh valid command holds still;
- :mod:`~fingers_marl.bridge.server` and :mod:`~fingers_marl.bridge.remote`: :func:`serve_hand`
  (:class:`HandServer`, ZeroMQ, many clients, each its fingers) and :class:`RemoteHandDriver` (a hand
  on another process or machine, every call with a timeout);
- :mod:`~fingers_marl.bridge.runner`: :class:`FingerMap` (agent -> driver and finger, each finger one
  agent at most), :class:`BridgeRunner` (the frame loop, on the wall clock if asked, logged to HDF5),
  :func:`finger_agents` (the paper's law, its release variant, the pressure PID or ``hold`` on every
  finger of a hand; :func:`check_bridge_controller` refuses the ground-truth ones), :func:`read_log`.

A real hand joins by implementing :class:`HandDriver` for its controller; served with
:func:`serve_hand`, it is driven from anywhere by the same runner and agents.
"""

from fingers_marl.bridge.drivers import FingerReading, HandDriver, HandInfo, ReplayHandDriver, SimHandDriver
from fingers_marl.bridge.remote import LinkFaults, RemoteHandDriver
from fingers_marl.bridge.runner import (
    BridgeRunner,
    FingerMap,
    RunLog,
    RunReport,
    check_bridge_controller,
    finger_agents,
    read_log,
)
from fingers_marl.bridge.server import HandServer, serve_hand, serving_in_thread
from fingers_marl.bridge.watchdog import GuardedHand, Watchdog, WatchdogEvent

__all__ = [
    "BridgeRunner",
    "FingerMap",
    "FingerReading",
    "GuardedHand",
    "HandDriver",
    "HandInfo",
    "HandServer",
    "LinkFaults",
    "RemoteHandDriver",
    "ReplayHandDriver",
    "RunLog",
    "RunReport",
    "SimHandDriver",
    "Watchdog",
    "WatchdogEvent",
    "check_bridge_controller",
    "finger_agents",
    "read_log",
    "serve_hand",
    "serving_in_thread",
]
