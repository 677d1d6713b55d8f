"""`fingers-marl report RUN_DIR`: one Markdown page whose every figure exists, from a tiny real sweep
(cheap Allegro pins) with a trial re-run from its row; the choice of trials to trace; the
disturbance drawn as scheduled; a clear error for a directory without results."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from slide_cases import laws, trial

from fingers_marl.cli import main
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.report import choose_trials, find_results, load_rows, write_run_report
from fingers_marl.evaluation.sweep import sweep, sweep_specs
from fingers_marl.evaluation.trial_media import disturbance_envelope


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A tiny sweep: the Allegro pin of the box, no hand and a push, two controllers that need no model."""
    out = tmp_path_factory.mktemp("run") / "stabilize"
    specs = sweep_specs(hands=["allegro"], finger_counts=[1], objects=["box"], humans=["none", "push"],
                        seeds=[0], controllers=["hold", "centralised"], seconds=0.4)
    sweep(specs, out / "results.jsonl", workers=1, progress=False)
    return out


def linked_files(page: str) -> list[str]:
    return re.findall(r"!\[[^]]*\]\(([^)]+)\)", page)


def test_the_report_links_figures_that_exist_and_re_runs_a_trial_with_its_gif(run_dir):
    rows, note = load_rows(find_results(run_dir.parent))  # a data directory finds its stabilize/ results
    assert len(rows) == 4 and note == f"4 rows of code version {rows[0]['code_version']}"
    page_path = write_run_report(rows, run_dir, traced=1, note=note, progress=False)
    page = page_path.read_text()
    links = linked_files(page)
    assert {"success_none.png", "success_push.png", "safety_margin.png", "reaction_latency.png",
            "slide_force.png"} <= set(links)
    traced = [link for link in links if link.startswith("trials/")]
    assert [link.rsplit("/", 1)[1] for link in traced] == ["traces.png", "trial.gif"]
    for link in links:
        assert (run_dir / link).stat().st_size > 0, link
    assert "| `hold_rate_hold` |" in page and "| hold | 2 (0) |" in page
    (traced_dir,) = (run_dir / "trials").iterdir()
    again = json.loads((traced_dir / "trial.json").read_text())
    original = next(r for r in rows if r["name"] == again["key"])
    assert again["success"] == original["success"] and again["safety_margin"] == original["safety_margin"]
    assert "Re-run here" not in page  # the re-run reproduced the stored outcome


def test_the_page_shows_each_arms_slide_and_force_and_the_equal_force_comparison(tmp_path):
    """Hand-made rows (tests/test_reproduce_slide.py): slip at 4 N against pressure at a start grip of
    4, 5 N; nothing re-run."""
    rows = [*laws(), trial("pressure", 0, (5.0, 5.0), (6.0, 8.0), grip=4.0),
            trial("pressure", 1, (5.0, 5.0), (1.0, 9.0), grip=4.0)]
    page = write_run_report(rows, tmp_path, traced=0, video=False, progress=False).read_text()
    assert "| pressure@4x | 2 | 5 | 7 |" in page and "| slip | 2 | 4 | 2.5 |" in page
    assert ("- `slip` slid 2.5 mm at 4 N, `pressure@4x` 7 mm at 5 N on the same 2 trials; `slip` slid "
            "less in 2 of them") in page
    assert "| `slide_less_at_equal_force` | True |" in page
    assert (tmp_path / "slide_force.png").stat().st_size > 0


def test_rows_of_older_code_versions_are_left_out(tmp_path):
    lines = [{"key": "a", "code_version": "old", "success": True},
             {"key": "b", "code_version": "new", "success": True}]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    rows, note = load_rows(find_results(tmp_path))
    assert [r["key"] for r in rows] == ["b"]
    assert note == "1 rows of code version new; 1 rows of other code versions left out"


def test_the_law_holding_where_holding_still_drops_is_traced_first():
    def row(controller, success, seed=0, task="grip", hand="allegro", n=3):
        return {"controller": controller, "success": success, "task": task, "hand": hand, "n_fingers": n,
                "object_name": "box", "human": "push", "seed": seed}

    rows = [row("hold", True, 0), row("slip", True, 0), row("slip", False, 1), row("hold", False, 2),
            row("slip", True, 2), row("slip", True, 0, "joint_hold", "pa10", 1), row("pressure", None, 0)]
    chosen = choose_trials(rows, 4)
    assert chosen == [rows[4], rows[3], rows[5], rows[2]]  # the contrast, the joint hold, a dropped trial
    assert choose_trials(rows, 1) == [rows[4]]
    assert choose_trials([row("hold", True)], 3) == [rows[0]]


def test_the_disturbance_is_drawn_as_scheduled():
    event = {"start_s": 0.2, "end_s": 0.6, "ramp_s": 0.1, "force_n": [3.0, 4.0, 0.0],
             "torque_nm": [0.0, 0.0, 0.02]}
    force, torque = disturbance_envelope([event], np.array([0.1, 0.25, 0.4, 0.55, 0.7]))
    np.testing.assert_allclose(force, [0.0, 2.5, 5.0, 2.5, 0.0])
    np.testing.assert_allclose(torque, [0.0, 0.01, 0.02, 0.01, 0.0])


def test_report_without_results_exits_2_naming_run_dir(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "RUN_DIR" in err and "results.jsonl" in err and "fingers-marl stabilize" in err
    (tmp_path / "results.jsonl").write_text("")
    assert main(["report", str(tmp_path)]) == 2
    assert "no trial's row" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--models", str(tmp_path / "nowhere")]) == 2
    assert "--models" in capsys.readouterr().err
    with pytest.raises(FingersMarlError, match="rows is empty"):
        write_run_report([], tmp_path)


def test_report_command_writes_the_page(run_dir, capsys):
    assert main(["report", str(run_dir), "--trials", "0"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out == {"report": str(run_dir / "report.md"), "rows": 4}
    assert "No trial to trace." in (run_dir / "report.md").read_text()
