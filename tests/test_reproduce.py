"""`reproduce`: its summary is a pure function of the sweep's rows (tested on hand-made rows, every
figure computed here by hand), its presets are sweeps `stabilize` could run, and the command runs its
steps in order, ending with the summary's JSON line. No test runs a preset."""

from __future__ import annotations

import json

import pytest

from fingers_marl.cli import main
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.reproduce import (
    PRESETS,
    QUICK_EVALUATION_CLASSIFIERS,
    QUICK_EVALUATION_TAU_F_FRAMES,
    get_preset,
    summarize_run,
)


def row(hand: str, n: int, obj: str, controller: str, success: bool | None, *, human: str = "push",
        seed: int = 0, margin: tuple = (1.3,), latency: tuple = ((40.0,),),
        failure_mode: str | None = None) -> dict:
    """A results row with the fields the summary and the report read (None success: not built)."""
    task = "joint_hold" if hand == "pa10" else "grip"
    name = f"{task}/{hand}/{n}/{obj}/{human}/{controller}/{seed}"
    if success is None:
        return {"key": name, "name": name, "task": task, "hand": hand, "n_fingers": n, "object_name": obj,
                "human": human, "seed": seed, "controller": controller, "success": None,
                "status": "not_built", "error": "the grasp did not close", "code_version": "test"}
    out = {"key": name, "name": name, "task": task, "hand": hand, "n_fingers": n, "object_name": obj,
           "human": human, "seed": seed, "controller": controller, "success": success,
           "dropped_at_s": None if success else 1.2, "safety_margin": list(margin),
           "settled_normal_force_n": [2 * m for m in margin], "slip_distance_mm": [0.5] * len(margin),
           "reaction_latency_ms": [list(f) for f in latency], "status": "done", "code_version": "test"}
    if failure_mode is not None:
        out["failure_mode"] = failure_mode
    return out


def two(hand, n, obj, controller, first, second, **kw) -> list[dict]:
    """Two seeds of one cell and controller."""
    return [row(hand, n, obj, controller, first, seed=0, **kw),
            row(hand, n, obj, controller, second, seed=1, **kw)]


@pytest.fixture
def rows() -> list[dict]:
    """Allegro 3 on the cup and Wessling 3 on the can: centralised holds both (feasible); the Allegro
    2-finger can: centralised drops one of two to a pivot under twist; the PA-10 box: no centralised."""
    return [
        *two("allegro", 3, "cup", "centralised", True, True),
        *two("allegro", 3, "cup", "slip", True, True, margin=(1.2, 1.05), latency=((30.0, 50.0), ())),
        *two("allegro", 3, "cup", "hold", True, False, failure_mode="slide"),
        *two("allegro", 3, "cup", "oracle", True, True),
        *two("allegro", 3, "cup", "release", True, True, margin=(1.25, 1.35)),
        *two("wessling", 3, "can", "centralised", True, True),
        *two("wessling", 3, "can", "slip", True, False, latency=((900.0,),)),  # BioTac SP: not counted
        *two("wessling", 3, "can", "hold", False, False),  # no failure_mode: an older row
        *two("wessling", 3, "can", "oracle", False, True),
        *two("wessling", 3, "can", "release", True, None, margin=(1.5,)),  # one not built
        row("allegro", 2, "can", "centralised", True, human="twist"),
        row("allegro", 2, "can", "centralised", False, human="twist", seed=1, failure_mode="pivot"),
        row("allegro", 2, "can", "slip", False, human="twist", margin=(0.2,), latency=((60.0,),)),
        row("pa10", 1, "box", "slip", True, margin=(1.1,), latency=((70.0,),)),
    ]


def test_the_summary_computes_every_figure_over_the_cells_centralised_holds(rows):
    s = summarize_run(rows, wall_s=12.345)
    assert s["wall_s"] == 12.3 and s["feasible_cells"] == 2
    assert s["hold_rate_min"] == 0.5  # slip: 1.0 on the Allegro cup, 0.5 on the Wessling can
    assert s["hold_rate_hold"] == 0.25  # hold: mean of 0.5 and 0.0
    assert s["hold_rate_gap_to_centralised"] == 25.0  # mean of (1 - 1) and (1 - 0.5), in points
    assert s["hold_rate_gap_to_oracle"] == 0.0  # (1 - 1) and (0.5 - 0.5)
    # release, held trials only, every finger: 1.25, 1.35, 1.25, 1.35, 1.5 (the not-built row left out)
    assert s["safety_margin_median_release"] == 1.35
    # slip or release, held trials: the Allegro cup's 1.05 finger is the lowest (the dropped 0.2 is not)
    assert s["safety_margin_min_at_rest"] == 1.05
    # slip on BioTac hands (Allegro, PA-10): 30, 50, 30, 50, 60, 70 -> 50; the Wessling's 900 left out
    assert s["reaction_latency_median_ms"] == 50.0
    # no pressure trial: the slide comparison (tests/test_reproduce_slide.py) says so
    assert s["why"] == {"slide_less_at_equal_force": "no 'pressure' trial ran in the sweep"}
    json.dumps(s, allow_nan=False)


def test_each_cell_and_each_infeasible_cell_carries_its_measured_figures(rows):
    s = summarize_run(rows, wall_s=None)
    cells = {(c["hand"], c["n_fingers"], c["object"], c["controller"]): c for c in s["cells"]}
    assert len(cells) == 13
    hold = cells[("wessling", 3, "can", "hold")]
    assert (hold["trials"], hold["held"], hold["hold_rate"]) == (2, 0, 0.0)
    assert hold["failure_modes"] == {"not recorded": 2}
    release = cells[("wessling", 3, "can", "release")]
    assert (release["trials"], release["not_built"], release["hold_rate"]) == (2, 1, 1.0)
    assert cells[("allegro", 3, "cup", "hold")]["failure_modes"] == {"slide": 1}
    assert cells[("allegro", 3, "cup", "slip")]["safety_margin_median"] == pytest.approx(1.125)
    assert cells[("allegro", 2, "can", "centralised")]["hold_rate_by_profile"] == {"twist": 0.5}
    allegro, pa10 = s["infeasible"]
    assert (allegro["hand"], allegro["n_fingers"], allegro["object"]) == ("allegro", 2, "can")
    assert allegro["centralised_hold_rate"] == 0.5
    assert allegro["failure_modes"] == {"pivot": 1} and allegro["dropped_by_profile"] == {"twist": 1}
    assert allegro["reason"] == "centralised dropped 1 of 2 trials; how: pivot 1; under: twist 1"
    assert pa10["centralised_hold_rate"] is None
    assert pa10["reason"] == "no centralised trial in the sweep for this cell"
    assert s["wall_s"] is None and s["why"] == {
        "wall_s": "not timed", "slide_less_at_equal_force": "no 'pressure' trial ran in the sweep"}


def test_missing_controllers_give_nulls_with_their_reason_never_nan():
    only_hold = two("allegro", 3, "cup", "hold", True, False)
    s = summarize_run(only_hold, wall_s=1.0)
    for key in ("hold_rate_min", "hold_rate_hold", "hold_rate_gap_to_centralised", "hold_rate_gap_to_oracle",
                "safety_margin_median_release", "safety_margin_min_at_rest", "reaction_latency_median_ms"):
        assert s[key] is None, key
    assert s["why"]["hold_rate_min"] == "no 'slip' trial ran in the sweep"
    assert s["why"]["hold_rate_hold"] == "no 'centralised' trial ran in the sweep"
    assert s["why"]["hold_rate_gap_to_oracle"] == "no 'oracle' trial ran in the sweep"
    assert s["why"]["safety_margin_median_release"] == "no 'release' trial ran in the sweep"
    assert [c["reason"] for c in s["infeasible"]] == ["no centralised trial in the sweep for this cell"]
    json.dumps(s, allow_nan=False)
    weak = two("allegro", 3, "cup", "centralised", True, False) + two("allegro", 3, "cup", "slip", True, True)
    assert summarize_run(weak, None)["why"]["hold_rate_min"] == (
        "no cell that 'centralised' holds in >= 95% of its trials")


def test_every_preset_is_a_sweep_stabilize_can_build():
    from fingers_marl.cli import _preset_specs

    quick = _preset_specs(get_preset("quick"))
    assert len(quick) == 5 * 3 * 6 * 2  # the preset's table: 5 cells, 3 profiles, 6 controllers, 2 seeds
    assert {s.controller for s in quick} == set(PRESETS["quick"].controllers)
    assert {(s.hand, s.n_fingers, s.object_name) for s in quick} == {
        ("wessling", 2, "box"), ("wessling", 2, "can"), ("wessling", 3, "box"), ("wessling", 3, "can"),
        ("allegro", 3, "box")}
    paper = _preset_specs(get_preset("paper"))
    assert len(paper) == 40 * 6 * 6 * 2  # (Allegro 1..4 + Wessling 1..5 + PA-10) x 4 objects
    assert {s.task for s in paper if s.hand == "pa10"} == {"joint_hold"}
    with pytest.raises(FingersMarlError, match="preset='fast' is not allowed"):
        get_preset("fast")


def test_reproduce_runs_its_steps_in_order_and_ends_with_the_summary(rows, tmp_path, monkeypatch, capsys):
    """collect, train and evaluate-predictor get the namespaces of their own command lines (data
    directory, quick flag and seed passed through); the sweep runs the preset's trials; the report is
    written from its rows; with --json the last line is the summary."""
    from fingers_marl import cli
    from fingers_marl.evaluation import report

    calls, grids = [], {}
    runs = {"collect": "_collect_run", "train": "_train_run", "evaluate-predictor": "_evaluate_run"}
    for command, function in runs.items():
        def run(args, *grid, command=command):
            grids[command] = grid  # the preset's horizons and classifiers, for evaluate-predictor
            return calls.append((command, args)) or 0
        monkeypatch.setattr(cli, function, run)
    monkeypatch.setattr(cli, "_reproduce_sweep", lambda specs, args: calls.append(("sweep", specs)) or rows)
    monkeypatch.setattr(report, "write_run_report",
                        lambda r, out, **kw: calls.append(("report", r)) or out / "report.md")
    assert main(["reproduce", "--data-dir", str(tmp_path), "--preset", "quick", "--seed", "3", "--json"]) == 0
    assert [command for command, _ in calls] == [*runs, "sweep", "report"]
    for command, args in calls[:3]:
        own = vars(cli.build_parser().parse_args([command]))
        own.pop("command")
        assert sorted(vars(args)) == sorted(own), command
        assert args.data_dir == str(tmp_path)
        if "quick" in own:  # collect and evaluate-predictor; train has one forest size
            assert args.quick is True, command
        if "seed" in own:
            assert args.seed == 3, command
    assert calls[3][1] == cli._preset_specs(get_preset("quick")) and calls[4][1] is rows
    assert grids["evaluate-predictor"] == (QUICK_EVALUATION_TAU_F_FRAMES, QUICK_EVALUATION_CLASSIFIERS)
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == {**summarize_run(rows, last["wall_s"]), "wall_s": last["wall_s"]}
    calls.clear()
    assert main(["reproduce", "--data-dir", str(tmp_path), "--preset", "paper", "--skip-evaluation"]) == 0
    assert [command for command, _ in calls] == ["collect", "train", "sweep", "report"]
    assert calls[0][1].quick is False  # the full collection
    assert not capsys.readouterr().out.strip().splitlines()[-1].startswith("{")  # no --json: no JSON line


def test_reproduce_refuses_an_unknown_preset(capsys):
    assert main(["reproduce", "--preset", "fast"]) == 2
    assert "--preset" in capsys.readouterr().err
