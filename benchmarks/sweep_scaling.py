"""How a sweep scales with processes: the same sweep on 1 process and on N (default 2), in one run.

The workload (``--grid``):

- ``quick`` (the default): the quick preset's sweep (``reproduce --preset quick``: its hands, finger
  counts, objects, disturbances, seeds and trial length) with the controllers that need no model
  (``hold``, ``pressure``, ``centralised``): several scenes, as every real sweep has;
- ``pin``: ``--trials`` trials of one finger of the Allegro hand pinning the box under a human push,
  holding still, each ``--seconds`` of simulated time: one scene, so the build that every worker
  pays once weighs most here (with 8 trials of 5 s it bounds the speedup near 1.8).

Each run writes its own results file and starts from an empty scene cache (a worker's first trial of
a scene closes the grasp, its later ones restore it). The 1-process run is ``sweep(workers=1)``: the
trials in this process, whose imports are done. The N-process run is ``sweep(workers=N)``: it pays
for starting its workers (a fork, or a spawn and its imports where this process runs other threads;
reported alone as ``pool_start_s``) as every sweep does. The machine's load average is
reported beside, and each run's ``cores_used`` (its CPU seconds, workers included, over its wall
time): other work on the cores lowers the speedup, so the two runs take turns ``--rounds`` times and
the best wall time of each counts.

    python benchmarks/sweep_scaling.py [--grid quick|pin] [--trials 8] [--seconds 5] [--workers 2]
                                       [--rounds 2]

Prints each run's wall time and a final JSON line with ``speedup_2_cores`` (the best 1-process wall
time over the best N-process one; named for N = 2), ``wall_1_process_s``, ``wall_n_processes_s``,
every run's ``walls_s``, ``pool_start_s``, ``speedup_2_cores_after_start`` (the same with the pool's start
taken off the N-process time: what a long sweep, whose start is amortised, sees) and the load
averages.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from fingers_marl.evaluation.reproduce import get_preset
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.evaluation.sweep import DONE, settle_window_for, sweep, sweep_specs, worker_context
from fingers_marl.fingers_env import clear_scene_cache

#: the cheap scene: one finger pins the box (the smallest scene that still has a human push)
SCENE = {"task": "pin", "hand": "allegro", "n_fingers": 1, "object_name": "box", "human": "push"}
#: the quick grid's controllers that run without a trained model
MODEL_FREE_CONTROLLERS = ("hold", "pressure", "centralised")


def _specs(grid: str, trials: int, seconds: float) -> list[TrialSpec]:
    if grid == "pin":
        return [TrialSpec(**SCENE, seed=seed, controller="hold", seconds=seconds,
                          settle_window_s=settle_window_for(seconds)) for seed in range(trials)]
    preset = get_preset("quick")
    return [spec for g in preset.grids
            for spec in sweep_specs(hands=g.hands, finger_counts=g.finger_counts, objects=g.objects,
                                    humans=preset.humans, seeds=range(preset.seeds),
                                    controllers=MODEL_FREE_CONTROLLERS, seconds=preset.seconds)]


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (a pool's workers, once shut)."""
    return sum(usage.ru_utime + usage.ru_stime
               for usage in (resource.getrusage(resource.RUSAGE_SELF),
                             resource.getrusage(resource.RUSAGE_CHILDREN)))


def _timed_sweep(specs: list[TrialSpec], path: Path, workers: int) -> tuple[float, float]:
    """Wall time and the cores the sweep had on average (its CPU seconds over its wall time)."""
    clear_scene_cache()
    cpu, started = _cpu_s(), time.perf_counter()
    rows = sweep(specs, path, workers=workers, progress=False)
    wall = time.perf_counter() - started
    if len(rows) != len(specs) or any(row["status"] != DONE for row in rows):
        raise SystemExit(f"the sweep on {workers} process(es) did not run every trial: {rows}")
    return wall, (_cpu_s() - cpu) / wall


def _pool_start_s(workers: int) -> float:
    """Starting ``workers`` processes as a sweep does (its start method; they import the sweep
    module), and one trivial task each."""
    started = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=worker_context(), initializer=_import_sweep) as pool:
        list(pool.map(abs, range(workers)))
    return time.perf_counter() - started


def _import_sweep() -> None:
    import fingers_marl.evaluation.sweep  # noqa: F401  (what a sweep's worker imports)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", choices=("quick", "pin"), default="quick",
                        help="the quick preset's model-free sweep, or one pinned scene")
    parser.add_argument("--trials", type=int, default=8, help="--grid pin: trials")
    parser.add_argument("--seconds", type=float, default=5.0, help="--grid pin: simulated time per trial")
    parser.add_argument("--workers", type=int, default=2, help="processes of the parallel run")
    parser.add_argument("--rounds", type=int, default=2,
                        help="1-process and N-process runs taken in turn this often; the best of each counts")
    args = parser.parse_args()
    specs = _specs(args.grid, args.trials, args.seconds)
    load_before = os.getloadavg()[0]
    walls: dict[int, list[float]] = {1: [], args.workers: []}
    cores: dict[int, list[float]] = {1: [], args.workers: []}
    with tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            for workers in walls:
                wall, used = _timed_sweep(specs, Path(scratch) / f"{round_}-{workers}.jsonl", workers)
                walls[workers].append(wall)
                cores[workers].append(used)
                print(f"round {round_ + 1}: {workers} process(es) {wall:.2f} s for {len(specs)} trials, "
                      f"{used:.2f} cores used on average", flush=True)
    start = _pool_start_s(args.workers)
    serial, parallel = min(walls[1]), min(walls[args.workers])
    after_start = round(serial / (parallel - start), 3) if parallel > start else None
    print(json.dumps({"speedup_2_cores": round(serial / parallel, 3),
                      "speedup_2_cores_after_start": after_start, "wall_1_process_s": round(serial, 2),
                      "wall_n_processes_s": round(parallel, 2), "workers": args.workers,
                      "walls_s": {str(k): [round(w, 2) for w in v] for k, v in walls.items()},
                      "cores_used": {str(k): [round(c, 2) for c in v] for k, v in cores.items()},
                      "pool_start_s": round(start, 2), "grid": args.grid, "trials": len(specs),
                      "seconds": specs[0].seconds,
                      "cores": os.cpu_count(), "load_average_before": round(load_before, 2),
                      "load_average_after": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
