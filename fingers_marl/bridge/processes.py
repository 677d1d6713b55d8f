"""One OS process per finger agent, each talking only to its own finger of its hand server.

:func:`run_finger_processes` starts one ``python -m fingers_marl.bridge.finger_process`` per agent of
a :class:`BridgeMap`: a fresh interpreter that gets its arguments on the command line and the key
through the environment, shares no memory with the others and has no channel to them (stdin closed,
its stdout read only by this parent). Each connects to its hand server claiming its one finger, so
the server shows it that finger alone, and runs its agent through a
:class:`~fingers_marl.bridge.runner.BridgeRunner` at the hand's frame rate: its own deadline
monitoring (overruns, skipped frames) and its own log. A process that fails or is killed is reported
as such; the others go on.

A :class:`BridgeMap` comes from a TOML file (:func:`load_bridge_map`)::

    [drivers.right]                  # a hand server
    address = "127.0.0.1:6000"
    key_file = "right.key"           # optional: else FINGERS_MARL_BRIDGE_KEY, else loopback's own

    [agents.right_thumb]             # an agent: its driver and finger (and, optionally, controller)
    driver = "right"
    finger = "thumb"
    controller = "slip"
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from fingers_marl.errors import FingersMarlError

#: a finger process's own time to start (an interpreter, the predictor loaded) beyond its frames
PROCESS_START_S = 60.0
#: a process may take this many times its frames' real time (a slow machine, a lockstep hand)
BUDGET_FACTOR = 10
#: the slowest sensor's frame period (BioTac, 100 Hz): the budget's unit when the rate is not known
SLOWEST_FRAME_PERIOD_S = 0.01
#: after the first process ends, the others have this long to end (lockstep stragglers, a lost server)
PROCESS_GRACE_S = 30.0


@dataclass(frozen=True)
class BridgeMap:
    """Drivers by name (address, key file) and agents by name (driver, finger, controller or None)."""

    drivers: dict[str, tuple[tuple[str, int], str | None]]
    agents: dict[str, tuple[str, str, str | None]]


def parse_address(text: object, where: str) -> tuple[str, int]:
    """HOST:PORT as (host, port), else an error naming ``where``."""
    host, _, port = str(text).rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise FingersMarlError(f"{where}: address {text!r} is not allowed; it must be HOST:PORT with a "
                               "port in 1..65535")
    return host, int(port)


def load_bridge_map(path: str | Path) -> BridgeMap:
    """The map in a TOML file, checked: every agent's driver exists, no finger taken twice."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise FingersMarlError(f"map {str(path)!r} is not a readable TOML file ({error})") from None
    drivers, agents = table.get("drivers"), table.get("agents")
    if not isinstance(drivers, dict) or not drivers or not isinstance(agents, dict) or not agents:
        raise FingersMarlError(f"map {str(path)!r} needs [drivers.NAME] tables (address) and [agents.NAME] "
                               "tables (driver, finger)")
    out_drivers = {}
    for name, d in drivers.items():
        where = f"map {str(path)!r}, driver {name!r}"
        if not isinstance(d, dict) or "address" not in d:
            raise FingersMarlError(f"{where} has no address")
        out_drivers[name] = (parse_address(d["address"], where), d.get("key_file"))
    out_agents, taken = {}, {}
    for name, a in agents.items():
        where = f"map {str(path)!r}, agent {name!r}"
        if not (isinstance(a, dict) and all(isinstance(a.get(k), str) for k in ("driver", "finger"))):
            raise FingersMarlError(f"{where} needs driver and finger (strings)")
        if a["driver"] not in out_drivers:
            raise FingersMarlError(f"{where}: driver {a['driver']!r} is not allowed; the map's drivers are "
                                   f"{sorted(out_drivers)}")
        slot = (a["driver"], a["finger"])
        if slot in taken:
            raise FingersMarlError(f"{where}: finger {a['finger']!r} of driver {a['driver']!r} is agent "
                                   f"{taken[slot]!r}'s already; a finger takes one agent")
        taken[slot] = name
        out_agents[name] = (a["driver"], a["finger"], a.get("controller"))
    return BridgeMap(out_drivers, out_agents)


def _command(agent: str, address: tuple[str, int], finger: str, controller: str, *, models_dir: str,
             frames: int, seed: int, log: Path | None, key_file: str | None) -> list[str]:
    command = [sys.executable, "-m", "fingers_marl.bridge.finger_process", "--agent", agent,
               "--address", f"{address[0]}:{address[1]}", "--finger", finger, "--controller", controller,
               "--models", models_dir, "--frames", str(frames), "--seed", str(seed)]
    if log is not None:
        command += ["--log", str(log)]
    if key_file is not None:
        command += ["--key-file", key_file]
    return command


def run_finger_processes(bridge_map: BridgeMap, *, controller: str, models_dir: str, frames: int, seed: int,
                         log_dir: str | Path | None = None, key_file: str | None = None,
                         frame_period_s: float = SLOWEST_FRAME_PERIOD_S) -> dict:
    """Run every agent of the map in its own process; per agent its run report (or its error).
    :func:`start_finger_processes` and :func:`collect` are its halves (a test kills one between).

    A driver's key is its map entry's key file, else ``key_file``, else the FINGERS_MARL_BRIDGE_KEY
    variable the processes inherit (else, on loopback, the built-in key). Logs: ``log_dir/AGENT.h5``.
    """
    started = start_finger_processes(bridge_map, controller=controller, models_dir=models_dir, frames=frames,
                                     seed=seed, log_dir=log_dir, key_file=key_file)
    try:
        return collect(started, PROCESS_START_S + BUDGET_FACTOR * frames * frame_period_s)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM here: each process ends its run, its log closed
        for process in started.values():
            process.terminate()
        return collect(started, PROCESS_GRACE_S)


def start_finger_processes(bridge_map: BridgeMap, *, controller: str, models_dir: str, frames: int, seed: int,
                           log_dir: str | Path | None = None,
                           key_file: str | None = None) -> dict[str, subprocess.Popen]:
    """One started process per agent of the map (see :func:`run_finger_processes`)."""
    started: dict[str, subprocess.Popen] = {}
    for agent, (driver, finger, own_controller) in bridge_map.agents.items():
        address, own_key_file = bridge_map.drivers[driver]
        log = Path(log_dir) / f"{agent.replace('/', '_')}.h5" if log_dir is not None else None
        command = _command(agent, address, finger, own_controller or controller, models_dir=models_dir,
                           frames=frames, seed=seed, log=log, key_file=own_key_file or key_file)
        started[agent] = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, env=dict(os.environ), text=True)
    return started


def collect(started: dict[str, subprocess.Popen], budget_s: float) -> dict:
    """Each process's last stdout line (its JSON report) or why it failed; none outlives the budget."""
    deadline, results = time.monotonic() + budget_s, {}
    first_end = None
    for agent, process in started.items():
        end = deadline if first_end is None else min(deadline, first_end + PROCESS_GRACE_S)
        try:
            out, err = process.communicate(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            results[agent] = {"error": "did not end in time; killed"}
            continue
        first_end = first_end or time.monotonic()
        lines = out.strip().splitlines()
        if process.returncode == 0 and lines:
            results[agent] = json.loads(lines[-1])
        else:
            message = (err.strip().splitlines() or [f"exit code {process.returncode}"])[-1]
            results[agent] = {"error": message, "returncode": process.returncode}
    return results
