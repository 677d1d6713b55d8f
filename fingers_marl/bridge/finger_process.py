"""One finger agent in its own process: ``python -m fingers_marl.bridge.finger_process --agent NAME ...``.

It connects to its hand server claiming one finger (the server shows it nothing else), builds that
finger's agent and runs it through a :class:`~fingers_marl.bridge.runner.BridgeRunner`; its last
stdout line is a JSON object: the agent, its finger, its run report and the watchdog holds of its
finger. A bad argument, a lost or foreign server: the message on stderr, exit code 2. Started by
:func:`~fingers_marl.bridge.processes.run_finger_processes`.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fingers_marl.errors import FingersMarlError


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fingers_marl.bridge.finger_process", description=__doc__)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--address", required=True, help="HOST:PORT of the hand server")
    parser.add_argument("--finger", required=True)
    parser.add_argument("--controller", required=True)
    parser.add_argument("--models", required=True, help="a `fingers-marl train` models folder")
    parser.add_argument("--frames", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log", default=None, help="this finger's HDF5 log")
    parser.add_argument("--key-file", default=None)
    return parser


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # the runner ends between frames, its log closed


def run(args: argparse.Namespace) -> dict:
    from fingers_marl.agents.baselines import PREDICTIVE_CONTROLLERS
    from fingers_marl.bridge.drivers import HandInfo
    from fingers_marl.bridge.processes import parse_address
    from fingers_marl.bridge.remote import RemoteHandDriver, hand_info
    from fingers_marl.bridge.runner import BridgeRunner, FingerMap, finger_agents
    from fingers_marl.bridge.wire import read_key
    from fingers_marl.evaluation.stabilize import load_predictors

    address, key = parse_address(args.address, "--address"), read_key(args.key_file)
    hand: HandInfo = hand_info(address, key=key)  # a look, no claim: the agent is made before it connects
    if args.finger not in hand.fingers:
        raise FingersMarlError(f"--finger {args.finger!r} is not allowed; the hand has {list(hand.fingers)}")
    info = hand.only((args.finger,))
    predictor = (load_predictors(Path(args.models)).get(info.sensor)
                 if args.controller in PREDICTIVE_CONTROLLERS else None)
    (agent,) = finger_agents("hand", info, args.controller, predictor).values()
    agent.reset(np.zeros(info.layout(args.finger).sensor.frame_len))  # its ONNX session built now, not
    driver = RemoteHandDriver(address, key=key, fingers=(args.finger,))  # while the hand waits for it
    # what start-up made (the predictor, numba's compiled code) is kept out of the collector's full
    # passes: one of them over that heap costs a frame period many times over
    gc.freeze()
    try:
        one_finger = FingerMap({args.agent: ("hand", args.finger)})
        runner = BridgeRunner({"hand": driver}, {args.agent: agent}, one_finger)
        report = runner.run(args.frames, seed=args.seed, log_path=args.log, overwrite=True)
        holds = [e for e in driver.events() if e["finger"] == args.finger]
    finally:
        driver.close()
    return {"agent": args.agent, "finger": args.finger, "report": report.as_dict(), "watchdog": holds}


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        print(json.dumps(run(args)), flush=True)
    except FingersMarlError as error:
        print(f"finger process {args.agent}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"finger process {args.agent}: interrupted before its run began", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
