"""The README's benchmark commands still run: each, on a tiny workload, ends with its JSON line.

No figure is checked here (timings never go into tests); this catches a benchmark that no longer
runs against the code it measures (``physics_iterations.py`` once read a setting that had become
None).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"

#: script, tiny arguments, keys its final JSON line must have
RUNS = [
    ("physics_iterations.py", ["--iterations", "50", "--steps", "20", "--repeats", "1"],
     {"iterations", "contact_points", "scene"}),
    ("env_speed.py", ["--wessling-steps", "40", "--allegro-steps", "4", "--rounds", "1"],
     {"wessling5_ratio", "wessling5_realtime_factor", "allegro4_ratio", "allegro4_realtime_factor"}),
    ("world_speed.py", ["--blocks", "1", "--steps", "30"], {"wessling5_contact_ratio"}),
    ("bridge_realtime.py", ["--frames", "30"],
     {"bridge_ratio", "clocked_hand_realtime_factor", "clocked_skipped_fraction", "clocked_missed_fraction"}),
    ("sweep_scaling.py", ["--grid", "pin", "--trials", "2", "--seconds", "0.2", "--rounds", "1"],
     {"speedup_2_cores", "wall_1_process_s", "wall_n_processes_s", "pool_start_s"}),
    ("disturbance_calibration.py", ["--hands", "pa10", "--objects", "box", "--profiles", "none", "tap",
                                    "--seeds", "1", "--seconds", "0.5"],
     {"drop_rate", "cells", "unbuildable"}),
    ("equal_force_slide.py", ["--hands", "allegro", "--humans", "push", "--seeds", "1", "--seconds", "0.6",
                              "--grips", "2", "--workers", "1"],
     {"slide_less_at_equal_force", "why", "slide_at_equal_force", "arms", "refined_grips", "not_built"}),
    ("decision_latency.py", ["--frames", "300"],
     {"decision_p50_us", "decision_p99_us", "decision_cpu_p99_us", "reference_decision_p99_us",
      "labels_equal", "frames_differing"}),
]


@pytest.mark.slow
@pytest.mark.parametrize(("script", "arguments", "keys"), RUNS, ids=[r[0] for r in RUNS])
def test_a_benchmark_runs_and_prints_its_json_line(script, arguments, keys, tmp_path):
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *arguments], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert keys <= set(result), f"{script} printed {sorted(result)}"
