"""The train and evaluate-predictor commands: inputs found, model files written, errors named."""

from __future__ import annotations

import json

import numpy as np

from fingers_marl.agents.predictors import load_predictor
from fingers_marl.cli import main
from fingers_marl.evaluation.datasets import DatasetWriter, synthetic_trial


def write_collection(path, sensor: str = "biotac") -> None:
    rng = np.random.default_rng(4)
    with DatasetWriter(path, hand="allegro", sensor=sensor) as writer:
        for name in ("ball", "box", "can"):
            writer.append(synthetic_trial(sensor, rng, object_name=name, hand="allegro"))


def test_train_writes_a_model_per_sensor_from_the_training_objects(tmp_path, capsys):
    (tmp_path / "collect").mkdir()
    write_collection(tmp_path / "collect" / "allegro.h5")
    assert main(["train", "--data-dir", str(tmp_path), "--tau-f", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    model = load_predictor(out["biotac"]["model"], sensor="biotac")
    assert model.tau_f_frames == 1 and model.features.kind == "raw_delta"
    assert out["biotac"]["objects"] == ["ball", "box"]  # the can is never trained on


def test_learning_commands_without_data_say_what_to_run(tmp_path, capsys):
    assert main(["train", "--data-dir", str(tmp_path)]) == 2
    assert "fingers-marl collect" in capsys.readouterr().err
    assert main(["evaluate-predictor", "--data-dir", str(tmp_path), "--json"]) == 2
