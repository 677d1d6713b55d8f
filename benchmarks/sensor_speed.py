"""Time to produce one sensor frame: 5 BioTac SP fingers (one 1 ms step) and 5 BioTacs (ten steps).

All five fingers are in contact and sliding with changing force, so every model path runs (Pac
vibration and bursts, electrodes every step on the SP). Frames are timed in short chunks of
CHUNK_FRAMES; the figure is the best chunk, as timeit reports the best repeat (on a shared
machine a long loop is always preempted: the best chunk is the code's cost, the median shows the
load). Also prints the median and the load average.
Final JSON line: {"frame_us_5_sp", "frame_us_5_biotac", ...}.
Target (issue 3): frame_us_5_sp <= 50. Run: python benchmarks/sensor_speed.py
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from fingers_marl.sensors import BioTacArray, get_sensor_spec
from fingers_marl.sensors import scripted as S

N_FINGERS = 5
CHUNKS = 300
CHUNK_FRAMES = 100
SEED = 7


def contacts(spec, rng: np.random.Generator, count: int) -> list:
    """Sliding contacts with a force and speed that change every step."""
    loc, nrm = S.surface_point(spec, -3e-3, 0.0)
    out = []
    for _ in range(count):
        f = rng.uniform(0.5, 4.0, N_FINGERS)
        v = rng.uniform(0.0, 0.03, N_FINGERS)
        out.append(S.make_contact(f, loc, nrm, tangential_force_tip_n=np.outer(-0.5 * f, (1, 0, 0)),
                                  sliding_velocity_tip_mps=np.outer(v, (1, 0, 0)), friction_coefficient=0.5))
    return out


def time_frames(name: str) -> tuple[float, float]:
    """(best, median) microseconds per delivered frame for N_FINGERS sensors."""
    spec = get_sensor_spec(name)
    rng = np.random.default_rng(SEED)
    sensor = BioTacArray(spec, N_FINGERS, rng, material="box")
    steps_per_frame = 1000 // spec.frame_rate_hz
    cs = contacts(spec, rng, 500)
    chunk_steps = CHUNK_FRAMES * steps_per_frame
    for c in cs * 2:  # warm up: caches, noise blocks
        sensor.step(c)
    per_frame = []
    step = sensor.step
    for i in range(CHUNKS):
        chunk = [cs[(i * chunk_steps + j) % len(cs)] for j in range(chunk_steps)]
        t0 = time.perf_counter()
        for c in chunk:
            step(c)
        per_frame.append((time.perf_counter() - t0) / CHUNK_FRAMES * 1e6)
    return min(per_frame), float(np.median(per_frame))


def main() -> None:
    sp_best, sp_median = time_frames("biotac_sp")
    bt_best, bt_median = time_frames("biotac")
    print(f"BioTac SP x{N_FINGERS}: {sp_best:.1f} us per 1 ms frame (median {sp_median:.1f})")
    print(f"BioTac    x{N_FINGERS}: {bt_best:.1f} us per 10 ms frame (median {bt_median:.1f})")
    print(json.dumps({"frame_us_5_sp": round(sp_best, 2), "frame_us_5_sp_median": round(sp_median, 2),
                      "frame_us_5_biotac": round(bt_best, 2), "frame_us_5_biotac_median": round(bt_median, 2),
                      "target_us_sp": 50, "load_average_1min": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
