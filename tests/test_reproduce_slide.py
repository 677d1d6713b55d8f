"""`reproduce`'s slide at equal or lower force: each law against the `pressure` arm of the lowest mean
settled force at or above its own, on the trials both ran; hand-made rows, every figure computed
here by hand; None with its reason where the rows cannot give it, never NaN or trivially true."""

from __future__ import annotations

import json

import pytest
from slide_cases import laws, trial

from fingers_marl.evaluation.reproduce import next_start_grip, slide_arms, slide_at_equal_force, summarize_run


def test_each_law_meets_the_lowest_pressure_arm_at_or_above_its_force():
    rows = [*laws(),
            # the sweep's pressure: 1.5 N, below both laws
            trial("pressure", 0, (1.5, 1.5), (9.0, 9.0)), trial("pressure", 1, (1.5, 1.5), (9.0, 9.0)),
            # start grip 3: mean exactly 3 N (release's), slides 0.5, 2, 5, 7 -> median 3.5 mm
            trial("pressure", 0, (3.0, 3.0), (0.5, 2.0), grip=3.0),
            trial("pressure", 1, (3.0, 3.0), (5.0, 7.0), grip=3.0),
            # start grip 4: mean 4 N (slip's), slides 2, 2, 2, 2
            trial("pressure", 0, (4.0, 4.0), (2.0, 2.0), grip=4.0),
            trial("pressure", 1, (4.0, 4.0), (2.0, 2.0), grip=4.0),
            # start grip 5: more force than both; never the one compared while a lower arm reaches
            trial("pressure", 0, (8.0, 8.0), (0.0, 0.0), grip=5.0),
            trial("pressure", 1, (8.0, 8.0), (0.0, 0.0), grip=5.0)]
    figure, comparisons, why = slide_at_equal_force(rows)
    slip, release = comparisons["slip"], comparisons["release"]
    assert slip == {"pressure_arm": "pressure@4x", "trials": 2, "force_mean_n": 4.0, "slide_median_mm": 2.5,
                    "pressure_force_mean_n": 4.0, "pressure_slide_median_mm": 2.0,
                    "pressure_force_over_law": 1.0, "slides_less": False,
                    "trials_slid_less": 1}  # seed 0: 1.5 against 2; seed 1: 3.5 against 2
    assert release["pressure_arm"] == "pressure@3x"  # equal force counts: 3 N against 3 N
    assert release["slides_less"] is True and release["trials_slid_less"] == 2
    assert figure is False and why is None  # slip slides more than pressure at its force
    arms = {a["arm"]: (a["trials"], a["force_mean_n"], a["slide_median_mm"]) for a in slide_arms(rows)}
    assert arms == {"slip": (2, 4.0, 2.5), "release": (2, 3.0, 1.0), "pressure": (2, 1.5, 9.0),
                    "pressure@3x": (2, 3.0, 3.5), "pressure@4x": (2, 4.0, 2.0), "pressure@5x": (2, 8.0, 0.0)}
    assert list(arms)[:3] == ["slip", "release", "pressure"]


def test_both_laws_sliding_less_is_true_and_the_summary_carries_it():
    rows = [*laws(), trial("pressure", 0, (5.0, 5.0), (6.0, 8.0), grip=4.0),
            trial("pressure", 1, (5.0, 5.0), (1.0, 9.0), grip=4.0)]
    s = summarize_run(rows, wall_s=None)
    assert s["slide_less_at_equal_force"] is True  # 2.5 and 1 mm against 7 mm, at 4 and 3 N against 5
    assert s["slide_at_equal_force"]["slip"]["pressure_slide_median_mm"] == 7.0
    assert s["slide_median_mm"] == {"slip": 2.5, "release": 1.0, "pressure@4x": 7.0}
    assert s["slide_force_mean_n"] == {"slip": 4.0, "release": 3.0, "pressure@4x": 5.0}
    assert "slide_less_at_equal_force" not in s["why"]


def test_only_the_trials_both_ran_are_compared():
    """A pressure trial without the law's, and a not-built law trial, stay out of the pair."""
    rows = [trial("slip", 0, (3.0, 3.0), (1.0, 1.0)), trial("slip", 1, (0.0, 0.0), (0.0, 0.0), success=None),
            trial("release", 0, (3.0, 3.0), (1.0, 1.0)),
            trial("pressure", 0, (3.0, 3.0), (2.0, 2.0), grip=3.0),
            trial("pressure", 1, (1.0, 1.0), (0.0, 0.0), grip=3.0),  # seed 1: slip was not built
            trial("pressure", 0, (3.0, 3.0), (2.0, 2.0), grip=3.0, human="tap")]  # slip did not run it
    figure, comparisons, why = slide_at_equal_force(rows)
    assert comparisons["slip"]["trials"] == 1 and comparisons["slip"]["pressure_force_mean_n"] == 3.0
    assert figure is True and why is None  # alone, the arm would be 2.33 N, below slip's 3 N


def test_the_sweeps_own_rows_give_none_with_the_forces_and_the_benchmark():
    """pressure at the default grip only, below both laws' force: not an equal-force comparison."""
    rows = [*laws(), trial("pressure", 0, (1.5, 1.5), (9.0, 9.0)),
            trial("pressure", 1, (1.0, 2.0), (9.0, 9.0))]
    s = summarize_run(rows, wall_s=None)
    assert s["slide_less_at_equal_force"] is None
    assert s["slide_at_equal_force"] == {"slip": None, "release": None}
    assert s["why"]["slide_less_at_equal_force"] == (
        "every 'pressure' arm presses less than 'slip' (pressure 1.50 N against 4.00 N on 2 trials); "
        "every 'pressure' arm presses less than 'release' (pressure 1.50 N against 3.00 N on 2 trials); "
        "benchmarks/equal_force_slide.py runs 'pressure' with raised start grips")
    json.dumps(s, allow_nan=False)


def test_missing_controllers_and_unshared_trials_are_named():
    no_pressure = slide_at_equal_force(laws())
    assert no_pressure[0] is None and no_pressure[2] == "no 'pressure' trial ran in the sweep"
    only_slip = [trial("slip", 0, (3.0, 3.0), (1.0, 1.0)), trial("pressure", 1, (9.0, 9.0), (2.0, 2.0))]
    figure, comparisons, why = slide_at_equal_force(only_slip)
    assert figure is None and comparisons == {"slip": None, "release": None}
    assert why == "no trial that both 'slip' and 'pressure' ran; no 'release' trial ran in the sweep"
    s = summarize_run([trial("hold", 0, (1.0, 1.0), (1.0, 1.0))], wall_s=None)
    assert s["slide_median_mm"] == {} and s["slide_less_at_equal_force"] is None
    json.dumps(s, allow_nan=False)


def test_the_force_is_the_episodes_mean_and_a_row_without_it_takes_every_row_to_the_settled_force():
    """The law starts light and presses late: over its episode it spends less than it settles at,
    while the fixed grip spends its grip all along. Compared at the episode's mean, slip (2 N) meets
    pressure@2x (2 N, sliding 3 mm) and slides less; at the settled force (4 N) it meets
    pressure@4x (4 N, 0.5 mm) and slides more."""
    rows = [trial("slip", s, (4.0, 4.0), (1.0, 1.0), episode_force_n=(2.0, 2.0)) for s in (0, 1)]
    rows += [trial("release", s, (3.0, 3.0), (1.0, 1.0), episode_force_n=(1.5, 1.5)) for s in (0, 1)]
    rows += [trial("pressure", s, (g, g), slide, grip=g, episode_force_n=(g, g))
             for s in (0, 1) for g, slide in ((2.0, (3.0, 3.0)), (4.0, (0.5, 0.5)))]
    figure, comparisons, why = slide_at_equal_force(rows)
    assert why is None and figure is True
    assert comparisons["slip"]["pressure_arm"] == "pressure@2x" and comparisons["slip"]["force_mean_n"] == 2.0
    settled, at_settled, _ = slide_at_equal_force(rows, "settled_normal_force_n")
    assert settled is False and at_settled["slip"]["pressure_arm"] == "pressure@4x"
    assert summarize_run(rows, wall_s=None)["slide_force_measure"] == "mean_normal_force_n"
    older = [*rows[:-1], trial("pressure", 1, (4.0, 4.0), (0.5, 0.5), grip=4.0)]  # no episode force
    assert summarize_run(older, wall_s=None)["slide_force_measure"] == "settled_normal_force_n"
    assert slide_at_equal_force(older) == (settled, at_settled, None)


def _pressure_arm(grip: float, force_n: float) -> list[dict]:
    return [trial("pressure", seed, (force_n, force_n), (1.0, 1.0), grip=grip) for seed in (0, 1)]


def test_a_new_grip_is_interpolated_between_the_arms_around_a_laws_force():
    """slip presses 4 N, release 3 N; arms at 2x (2 N) and 6x (6 N): force = grip, so the line gives
    slip's 4 N x 1.005 at grip 4.02; once slip's arm is within the tolerance, release is next."""
    rows = [*laws(), *_pressure_arm(2.0, 2.0), *_pressure_arm(6.0, 6.0)]
    assert next_start_grip(rows) == 4.02
    rows += _pressure_arm(4.02, 4.02)  # slip's arm 0.5 % above; release's (4.02 N) 34 % above its 3 N
    assert next_start_grip(rows, tolerance=0.02) == 3.03  # 3 N x 1.01, between 2x and 4.02x
    rows += _pressure_arm(3.03, 3.03)
    assert next_start_grip(rows, tolerance=0.02) is None  # both within 2 %
    comparisons = slide_at_equal_force(rows)[1]
    assert comparisons["release"]["pressure_arm"] == "pressure@3.03x"
    assert comparisons["release"]["pressure_force_over_law"] == pytest.approx(1.01)


def test_no_grip_is_proposed_without_an_arm_on_each_side_or_room_between_them():
    above_only = [*laws(), *_pressure_arm(6.0, 6.0)]
    assert next_start_grip(above_only) is None  # nothing below either law to interpolate from
    tight = [*laws(), *_pressure_arm(2.99, 2.9), *_pressure_arm(3.0, 3.5), *_pressure_arm(6.0, 6.0),
             *_pressure_arm(3.99, 3.9), *_pressure_arm(4.0, 4.5)]
    assert next_start_grip(tight) is None  # the bracketing grips are a step apart: no grip between
    assert next_start_grip([*tight, *_pressure_arm(4.02, 4.6)]) is None  # the nearest above counts
    assert next_start_grip(tight, tolerance=0.2) is None  # and within a wider tolerance anyway
