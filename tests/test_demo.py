"""The scene demo command writes its plot and a summary a user can read."""

from __future__ import annotations

import json

from fingers_marl.cli import main


def test_demo_pins_a_box_and_writes_plot_and_summary(tmp_path, capsys):
    assert main(["demo", "--task", "pin", "--fingers", "1", "--object", "box", "--seconds", "0.3",
                 "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (tmp_path / "forces.png").stat().st_size > 0
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert summary["object_moved_mm"] < 1.0
    assert summary["final_normal_force_n"]["index"] > summary["least_holding_force_n"]


def test_demo_names_a_bad_object(capsys):
    assert main(["demo", "--object", "mug"]) == 2
    err = capsys.readouterr().err  # by the flag, before any scene is built
    assert "argument --object" in err and "'mug'" in err and "'ball', 'box', 'can', 'cup'" in err


def test_env_command_prints_agents_and_runs_steps(capsys):
    assert main(["env", "--task", "pin", "--fingers", "1", "--object", "box", "--steps", "5"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["agents"]["index_1"]["observation"] == [52] and summary["steps"] == 5
    assert not summary["dropped"]  # held still, the pinned box stays
