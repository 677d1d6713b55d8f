"""Sweeps: resumable exactly (the key is the full specification), a torn or killed run loses only
the trials in flight, trials that cannot be built are tried again, no run without its models, and
the same rows from a process pool as from this process."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import asdict, fields

import numpy as np
import pytest

from fingers_marl.agents.centralised import CentralisedParameters
from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.agents.pressure import PressureParameters
from fingers_marl.agents.slip_control import ControlLaw, ReleaseParameters
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation import sweep as sweep_module
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.report import summarize
from fingers_marl.evaluation.stabilize import ControllerParameters, TrialSpec, run_trial
from fingers_marl.evaluation.sweep import (
    DONE,
    NOT_BUILT,
    ResultsFile,
    plan,
    read_results,
    sweep,
    sweep_specs,
    trial_key,
    worker_context,
)

#: a cheap trial: one Allegro finger pins the box and holds still (no predictor)
CHEAP = {"task": "pin", "hand": "allegro", "n_fingers": 1, "object_name": "box", "human": "none",
         "controller": "hold", "seconds": 0.3, "settle_window_s": 0.1}


def cheap(seed: int, **changes) -> TrialSpec:
    return TrialSpec(seed=seed, **(CHEAP | changes))


def lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory):
    """A models directory with a tiny BioTac predictor (the Allegro hand's sensor)."""
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    out = tmp_path_factory.mktemp("models")
    train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 5}).save(out / "biotac.model")
    return out


def test_a_sweep_appends_and_skips_what_it_has(tmp_path):
    specs = sweep_specs(hands=["allegro"], finger_counts=[1, 5], objects=["box"], humans=["none"],
                        seeds=[0, 1], controllers=["hold"], seconds=0.3)
    assert [s.n_fingers for s in specs] == [1, 1]  # the Allegro hand has no five-finger grip
    results = tmp_path / "results.jsonl"
    sweep(specs[:1], results, workers=1, progress=False)
    rows = sweep(specs, results, workers=1, progress=False)
    assert len(results.read_text().splitlines()) == 2 and len(rows) == 2
    assert [r["name"] for r in rows] == [s.key for s in specs] and {r["status"] for r in rows} == {DONE}
    (summary,) = summarize(rows)
    assert summary["trials"] == 2 and summary["success_rate"] == 1.0
    assert sweep(specs, results, workers=1, progress=False) == rows  # as the file has them


def _changed(value):
    if isinstance(value, bool):
        return not value
    if isinstance(value, int | float):
        return value + 1
    if isinstance(value, str):
        return value + "-other"
    return (value, "other")


def test_the_key_names_every_field_the_model_every_controller_parameter_and_the_code(models_dir, monkeypatch):
    spec = cheap(0, controller="slip")
    key = trial_key(spec, predictor="a" * 64)
    for field in fields(TrialSpec):  # fields added later are covered too
        other = copy.copy(spec)
        object.__setattr__(other, field.name, _changed(getattr(spec, field.name)))
        assert trial_key(other, predictor="a" * 64) != key, field.name
    assert trial_key(spec, predictor="b" * 64) != key
    changed = {"law": ControlLaw(l_max=4.0), "release": ReleaseParameters(quiet_s=0.5),
               "pressure": PressureParameters(target_pdc_counts=50.0),
               "centralised": CentralisedParameters(margin=0.5)}
    for name, value in changed.items():  # each controller's parameters are in the key
        params = ControllerParameters(**{name: value})
        assert trial_key(spec, predictor="a" * 64, params=params) != key, name
    assert trial_key(spec, predictor="a" * 64, params=ControllerParameters()) == key
    monkeypatch.setattr(sweep_module, "code_version", lambda: "0.0.0+gdifferent")
    assert trial_key(spec, predictor="a" * 64) != key


def test_a_retrained_model_reruns_the_trials_that_run_it_and_no_others(models_dir, tmp_path):
    specs = [cheap(0, controller="slip"), cheap(0, controller="hold")]
    (slip, hold), _ = plan(specs, models_dir)
    assert slip.predictor and hold.predictor is None
    other = tmp_path / "models"
    other.mkdir()
    rng = np.random.default_rng(10)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 5}).save(other / "biotac.model")
    (slip_again, hold_again), _ = plan(specs, other)
    assert slip_again.key != slip.key and hold_again.key == hold.key


def test_a_sweep_without_its_models_refuses_to_start(tmp_path):
    results = tmp_path / "results.jsonl"
    with pytest.raises(FingersMarlError, match=r"'slip' needs a trained model for sensor 'biotac'.*"
                                               r"fingers-marl train"):
        sweep([cheap(0, controller="slip"), cheap(0)], results, tmp_path / "models", progress=False)
    assert not results.exists()  # nothing ran, nothing was written


def test_a_damaged_model_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "biotac.model").write_bytes(b"not a model")
    with pytest.raises(FingersMarlError, match="is not a fingers-marl slip predictor"):
        sweep([cheap(0, controller="slip")], tmp_path / "results.jsonl", tmp_path, progress=False)


def test_a_trial_that_cannot_be_built_is_recorded_and_tried_again(tmp_path):
    """The Allegro hand has no five-finger grip: the env refuses it before building anything."""
    results = tmp_path / "results.jsonl"
    broken = TrialSpec("grip", "allegro", 5, "box", "none", seed=0, controller="hold", seconds=0.3,
                       settle_window_s=0.1)
    (row,) = sweep([broken], results, workers=1, progress=False)
    assert row["status"] == NOT_BUILT and row["success"] is None and "fingers=5" in row["error"]
    sweep([broken], results, workers=1, progress=False)
    assert [r["status"] for r in lines(results)] == [NOT_BUILT, NOT_BUILT]  # tried again, not skipped


def test_a_torn_last_line_is_dropped_and_its_trial_runs_again(tmp_path):
    results = tmp_path / "results.jsonl"
    specs = [cheap(0), cheap(1)]
    sweep(specs[:1], results, workers=1, progress=False)
    (first,) = lines(results)
    torn = json.dumps({"key": plan(specs[1:])[0][0].key, "status": DONE})[:25]
    with results.open("a") as out:
        out.write(torn)  # a run killed while writing its second line
    assert read_results(results)[1] == len(json.dumps(first)) + 1
    rows = sweep(specs, results, workers=1, progress=False)
    assert lines(results)[0] == first and len(lines(results)) == 2  # parses; the first trial not rerun
    assert [r["name"] for r in rows] == [s.key for s in specs]


def test_a_damaged_line_inside_the_file_is_named_not_skipped(tmp_path):
    results = tmp_path / "results.jsonl"
    results.write_text('{"key": "a", "status": "done"}\nnot json\n{"key": "b", "status": "done"}\n')
    with pytest.raises(FingersMarlError, match="line 2 is not a results row"):
        sweep([cheap(0)], results, workers=1, progress=False)


def test_one_sweep_at_a_time_writes_a_results_file(tmp_path):
    with ResultsFile(tmp_path / "results.jsonl"), pytest.raises(FingersMarlError, match="another sweep"):
        sweep([cheap(0)], tmp_path / "results.jsonl", workers=1, progress=False)


@pytest.mark.parametrize(("arguments", "message"), [
    ({"workers": 0}, "workers=0 is not allowed"),
    ({"backend": "slurm"}, "backend='slurm' is not allowed"),
    ({"address": "head:6379"}, "address='head:6379' is not allowed with backend='pool'"),
    ({"models_dir": {"biotac": None}}, "models_dir=dict is not allowed"),  # loaded predictors: not sent
])
def test_bad_sweep_arguments_are_named(tmp_path, arguments, message):
    with pytest.raises(FingersMarlError, match=message):
        sweep([cheap(0)], tmp_path / "results.jsonl", progress=False, **arguments)
    assert not (tmp_path / "results.jsonl").exists()


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(FingersMarlError, match=r"pip install 'fingers-marl\[ray\]'"):
        sweep([cheap(0)], tmp_path / "results.jsonl", backend="ray", progress=False)


def _figures(row: dict) -> dict:
    """What a trial measured (not where or by which code it ran)."""
    return {k: v for k, v in row.items() if k not in ("key", "name", "status", "predictor", "params",
                                                       "code_version")}


@pytest.mark.slow
def test_a_process_pool_gives_the_rows_this_process_gives(tmp_path):
    specs = [cheap(0, human="push"), cheap(1, human="push"), cheap(2)]
    rows = sweep(specs, tmp_path / "results.jsonl", workers=2, progress=False)
    alone = [run_trial(spec) for spec in specs]
    assert [_figures(r) for r in rows] == [_figures(r) for r in alone]


SWEEP_SCRIPT = """
import sys
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.evaluation.sweep import sweep

if __name__ == "__main__":
    specs = [TrialSpec(seed=seed, **{cheap!r}) for seed in range({n})]
    sweep(specs, sys.argv[1], workers=2, progress=False)
"""


@pytest.mark.slow
def test_a_sweep_killed_with_sigkill_loses_only_the_trials_in_flight(tmp_path):
    """SIGKILL once the first lines are on disk, rerun: every trial once in the file, which parses,
    and the trials finished before the kill are not run again."""
    n = 8
    script = tmp_path / "run_sweep.py"
    script.write_text(textwrap.dedent(SWEEP_SCRIPT.format(cheap=CHEAP, n=n)))
    results = tmp_path / "results.jsonl"
    run = subprocess.Popen([sys.executable, str(script), str(results)], start_new_session=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and run.poll() is None:
        if results.exists() and results.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.05)
    assert run.poll() is None, run.stderr.read().decode()[-2000:]
    os.killpg(run.pid, signal.SIGKILL)  # the sweep and its workers, as `kill -9` of a job
    run.wait()
    run.stderr.close()
    before = read_results(results)[0]
    assert 1 <= len(before) < n
    specs = [cheap(seed) for seed in range(n)]
    rows = sweep(specs, results, workers=2, progress=False)
    written = lines(results)  # every line parses
    assert sorted(r["key"] for r in written) == sorted(job.key for job in plan(specs)[0])  # each once
    assert all(r["status"] == DONE for r in written) and len(rows) == n
    assert {r["key"]: r for r in written[:len(before)]} == before  # not run again


@pytest.mark.slow
def test_the_ray_backend_writes_the_same_rows(tmp_path):
    pytest.importorskip("ray")
    specs = [cheap(0), cheap(1)]
    local = sweep(specs, tmp_path / "pool.jsonl", workers=1, progress=False)
    remote = sweep(specs, tmp_path / "ray.jsonl", workers=2, backend="ray", progress=False)
    assert [_figures(r) for r in remote] == [_figures(r) for r in local]
    assert [r["key"] for r in remote] == [r["key"] for r in local]


def test_rows_carry_their_provenance(tmp_path):
    (row,) = sweep([cheap(0)], tmp_path / "results.jsonl", workers=1, progress=False)
    assert row["code_version"] == sweep_module.code_version() and row["predictor"] is None
    assert row["params"] == asdict(ControllerParameters()) and row["name"] == cheap(0).key


def test_a_worker_on_another_node_refuses_other_code_and_a_local_one_trusts_its_imports(monkeypatch):
    """On Ray a node may run other code than the sweep's key names: its trials are not built (and so
    run again). A local worker imported the sweep's own files when it started; a commit made since
    changes the version string only."""
    monkeypatch.setattr(sweep_module, "_WORKER", {})
    sweep_module._start_worker({}, None, "0.0.0+gother", True)
    row = json.loads(sweep_module._run_job(sweep_module._Job("k", cheap(0), None)))
    assert row["status"] == NOT_BUILT and "install the same code on every node" in row["error"]
    assert row["code_version"] == "0.0.0+gother"  # the key's version, whoever ran it
    sweep_module._start_worker({}, None, "0.0.0+gother", False)
    assert "error" not in sweep_module._WORKER


def test_a_sweep_leaves_no_thread_behind_so_the_next_one_forks(tmp_path):
    """Its progress bar starts no monitor thread, so a later sweep's workers start by fork."""
    sweep([cheap(0)], tmp_path / "results.jsonl", workers=1, progress=True)
    assert threading.active_count() == 1, [t.name for t in threading.enumerate()]
    assert worker_context().get_start_method() == "fork"
