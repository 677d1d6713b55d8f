"""Disturbance calibration: how often fingers that keep still (``hold``) drop the object, per profile.

The default sweep of issue 17 under ``hold``: Allegro 1..4 fingers, Wessling 1..5, the PA-10 joint
hold; ball, box, can and cup; every disturbance profile; a few seeds; 3 s episodes. Every finger
agent sends zero joint velocities (its servos hold their set-points, which is what ``hold`` does);
the human agents act as scripted. The grasp starts as a stabilisation trial's does
(``fingers_marl.evaluation.stabilize.TrialSpec``: 1.3 times the least holding force, at least 1 N).
A cell whose grasp cannot be built (no plan, or a closing that fails) is listed as ``unbuildable``.

``--firm`` starts every grasp pressing far harder (``FIRM_GRASP``): what pressing harder, up to the
fingers' torque limits, would save. A trial that still drops from the firm grasp is beyond what
pressing can hold (the cells listed as ``firm_drops``), so no controller that only presses saves it.

``--scale`` multiplies every profile's magnitudes (an exploration aid for choosing the defaults).

The last line is JSON: ``drop_rate`` per profile and ``overall`` (every profile but ``none``), the
trials behind them, ``cells`` (``hand/fingers/object`` -> profile -> drops/trials, with the drop
times), ``unbuildable`` and ``wall_s``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fingers_marl.agents import humans
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.fingers_env import FingersEnv
from fingers_marl.scenes.builders import GraspSettings, sweep_task

#: (hand, finger counts) of the default sweep (issue 17, "Sweeps")
HANDS = (("allegro", (1, 2, 3, 4)), ("wessling", (1, 2, 3, 4, 5)), ("pa10", (1,)))
OBJECTS = ("ball", "box", "can", "cup")
PROFILES = tuple(humans.DISTURBANCE_PROFILES)
#: the trials' grasp (TrialSpec's defaults) and the firm one of --firm: every finger presses three
#: times the least holding force and at least 3 N, or what its torque limits allow (a closing
#: accepts a finger whose servo saturates at a quarter of its target or more: the Allegro thumbs
#: reach 2.1..2.9 N, the index 4.3..5.1 N; assumption)
TRIAL_GRASP = GraspSettings(initial_force_ratio=TrialSpec.initial_force_ratio,
                            min_initial_force_n=TrialSpec.min_initial_force_n)
FIRM_GRASP = GraspSettings(initial_force_ratio=3.0, min_initial_force_n=3.0, min_close_fraction=0.25)
DEFAULT_SECONDS = TrialSpec.seconds


def scale_profiles(scale: float) -> None:
    """Multiply every profile's magnitudes by ``scale`` (in this process)."""
    for name, profile in list(humans.DISTURBANCE_PROFILES.items()):
        humans.DISTURBANCE_PROFILES[name] = dataclasses.replace(
            profile, force_n=profile.force_n * scale, torque_nm=profile.torque_nm * scale)


def run_cell(job: tuple) -> dict:
    """Every profile and seed on one (hand, fingers, object) cell: drops and drop times."""
    hand, n, obj, profiles, seeds, seconds, firm, scale = job
    scale_profiles(scale)
    task = sweep_task(hand, n)
    cell: dict = {"cell": f"{hand}/{n}/{obj}", "profiles": {}}
    try:
        for profile in profiles:
            env = FingersEnv(task=task, hand=hand, fingers=n, object=obj, human=profile,
                             grasp=FIRM_GRASP if firm else TRIAL_GRASP)
            env.max_cycles = int(round(seconds / env.dt_s))
            drops = []
            for seed in seeds:
                env.reset(seed=seed)
                still = {agent: np.zeros(env.action_space(agent).shape) for agent in env.finger_agents}
                while env.agents:
                    _, _, terminations, _, infos = env.step(still)
                first = infos[env.finger_agents[0]]
                drops.append(round(first["time_s"], 3) if first["dropped"] else None)
            env.close()
            cell["profiles"][profile] = drops
    except FingersMarlError as error:
        cell["unbuildable"] = str(error)
    return cell


def summarize(cells: list[dict], profiles: tuple[str, ...]) -> dict:
    """Drop rate per profile and over every profile but ``none``."""
    out: dict = {"drop_rate": {}, "trials": {}}
    total = dropped = 0
    for profile in profiles:
        times = [t for c in cells for t in c["profiles"].get(profile, [])]
        drops = sum(t is not None for t in times)
        out["drop_rate"][profile] = round(drops / len(times), 3) if times else None
        out["trials"][profile] = len(times)
        if profile != "none":
            total, dropped = total + len(times), dropped + drops
    out["drop_rate"]["overall"] = round(dropped / total, 3) if total else None
    out["trials"]["overall"] = total
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="seeds 0..N-1 per cell and profile")
    parser.add_argument("--seconds", type=float, default=DEFAULT_SECONDS)
    parser.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=PROFILES)
    parser.add_argument("--hands", nargs="+", default=[h for h, _ in HANDS], choices=[h for h, _ in HANDS])
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=OBJECTS)
    parser.add_argument("--firm", action="store_true", help="start from the firm grasp (FIRM_GRASP)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every profile's magnitudes")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    args = parser.parse_args()
    start = time.perf_counter()
    seeds = tuple(range(args.seeds))
    jobs = [(hand, n, obj, tuple(args.profiles), seeds, args.seconds, args.firm, args.scale)
            for hand, counts in HANDS if hand in args.hands for n in counts for obj in args.objects]
    cells = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for cell in pool.map(run_cell, jobs):
            cells.append(cell)
            print(json.dumps(cell), file=sys.stderr, flush=True)
    built = [c for c in cells if "unbuildable" not in c]
    report = summarize(built, tuple(args.profiles))
    report["cells"] = {c["cell"]: c["profiles"] for c in built}
    report["unbuildable"] = {c["cell"]: c["unbuildable"] for c in cells if "unbuildable" in c}
    if args.firm:
        report["firm_drops"] = sorted(f"{c['cell']}/{p}" for c in built for p, times in c["profiles"].items()
                                      if any(t is not None for t in times))
    report.update(seeds=args.seeds, seconds=args.seconds, firm=args.firm, scale=args.scale,
                  wall_s=round(time.perf_counter() - start, 1))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
