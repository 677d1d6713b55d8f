"""``fingers-marl reproduce``: the presets of the paper's experiment and the one summary it ends with.

The summary's keys (:func:`summarize_run`; a cell is a hand x finger count x object, its trials
every profile and seed of the sweep, not-built trials counted but never averaged in):

* ``hold_rate_min``: the lowest ``slip`` hold rate over the feasible cells, those ``centralised``
  holds in at least 95 % of their trials; ``hold_rate_hold``: ``hold``'s mean over the same cells;
  ``hold_rate_gap_to_centralised`` / ``_to_oracle``: the mean over them of that controller's hold
  rate minus ``slip``'s, in percentage points.
* ``safety_margin_median_release``: the median settled margin (``run_trial``'s ``safety_margin``)
  of every finger in the held ``release`` trials; ``safety_margin_min_at_rest``: the lowest settled
  margin of any finger in a held ``slip`` or ``release`` trial (every cell: a held trial's margin is
  its own, whether or not ``centralised`` holds the cell).
* ``reaction_latency_median_ms``: the median over every reaction of every finger of the ``slip``
  trials on BioTac hands (Allegro, PA-10).
* ``slide_median_mm`` / ``slide_force_mean_n``: per arm of ``slip``, ``release`` and ``pressure``
  (:func:`slide_arms`), the median slide of every finger and the mean force of every finger over
  every trial that ran (``slide_force_measure``: the row field it reads, below);
  ``slide_less_at_equal_force``: whether ``slip`` and ``release`` each slide less than ``pressure``
  at equal or lower mean force, ``slide_at_equal_force`` the two comparisons it rests on
  (:func:`slide_at_equal_force`, below).
* ``cells``: per cell and controller its figures (:func:`figures_of`); ``infeasible``: the cells
  that are not feasible, each with its trials' failure modes (the rows' ``failure_mode``) and the
  profiles they dropped under; ``why``: for each figure that is None, why.

A preset names what each step runs: the collection, the training and the predictor evaluation in
their quick or full form, and the stabilisation sweep's grids (hands x finger counts x objects x
disturbance profiles x controllers x seeds, each grid a cross product as ``fingers-marl stabilize``
takes it). The command (``fingers_marl.cli``) runs the steps; :func:`summarize_run` turns the sweep's
rows into the issue's figures (issue 17, "The main job").

Slide at equal or lower force (issue 17). The law presses when it predicts slip, ``pressure`` holds
the grip it started with, so in the sweep the law slides less at about twice ``pressure``'s force:
that compares two forces, not two controllers. The comparison a fixed grip deserves is a fixed grip
as strong as the law's: ``pressure`` with a raised start grip (``TrialSpec.initial_force_ratio``:
its target is the grounded Pdc it starts with, so the whole episode is at that grip), on the same
trials (hand, fingers, object, profile, seed, duration). An *arm* is a controller at one start grip,
labelled ``pressure@4x`` where that differs from the sweep's default (:data:`DEFAULT_START_GRIP`).
For each of ``slip`` and ``release`` the arm compared is the ``pressure`` arm whose mean
force over the trials both ran is the lowest at or above the law's own; the law slides less when its
median slide over those trials is below that arm's (the laws at the sweep's start grip). Both sides
count every trial that ran, held or dropped (a dropped trial's slide is in its median, so its force
is in its mean). The force is each finger's mean over its whole episode (``mean_normal_force_n``):
the force a grip spends, which for ``pressure`` is its start grip all along and for the laws the
light start grip plus whatever they pressed, for as long as they pressed it. Rows of older sweeps
keep only the settled force (the mean over the last ``settle_window_s``); a comparison over any
such row reads every row's settled force (``slide_force_measure`` says which). ``slip`` only
presses, so its settled force is about the most it pressed: at settled force the comparison leans
toward ``pressure``. The arm is chosen by force alone, never by slide. The sweep's own rows hold
``pressure`` at the default grip only, below the law's force, so there the figure is None with its
reason; ``benchmarks/equal_force_slide.py`` runs the raised arms. How equal the forces are depends on
how close an arm comes above the law's force: a fixed grip's slide falls steeply with its force (in
session 25, 0.47 mm at 2.31 N and 0.18 mm at 2.34 N), so the benchmark adds arms between the two
that bracket a law's force (:func:`next_start_grip`) until the one compared presses within
:data:`EQUAL_FORCE_TOLERANCE` of it; each comparison says how much more its arm pressed
(``pressure_force_over_law``).

The presets (wall times on the shared 2-core machine):

=========  ==========================================================  ============================
preset     sweep                                                       wall time
=========  ==========================================================  ============================
quick      Wessling 2 and 3 fingers on the box and the can, the        420 s (2026-12-25, quiet):
           Allegro tripod on the box (5 cells); profiles tap, push,    collect 69 s, train 30 s,
           pull; 6 controllers; 2 seeds; 2 s episodes: 180 trials (a   evaluate-predictor 213 s
           Wessling trial costs 3..16 s of one core, an Allegro one    (tau_f 0, 2, 10; 3
           1..2 s); predictors evaluated at tau_f 0, 2 and 10 with     classifiers; 2 processes),
           logistic regression, random forest and the spectral one     sweep 99 s, report 9 s
paper      Allegro 1..4 fingers, Wessling 1..5, the PA-10 joint hold;  about 3216 s (2026-12-25,
           every object; every profile; 6 controllers; 2 seeds; 3 s    quiet, two runs): collect
           episodes (2880 trials, 144 of them the Wessling 4- and      298 s, train 114 s,
           5-finger ball, which cannot be built); the full collection; evaluate-predictor 1244 s
           the predictors evaluated on every horizon, classifier and   (2 processes), sweep
           feature set at ``evaluate-predictor --quick``'s budget per  1548 s, report 12 s
           fit (30 trees, 15 000 rows: the budget the README's
           predictor figures are measured with)
=========  ==========================================================  ============================

The quick grid was chosen on a first sweep (this machine, 2026-12-18, the quick predictors): on the
four Wessling cells ``centralised`` held every trial while ``hold`` dropped 17..50 % of them, so they
separate the controllers; the Allegro tripod on the box (which ``centralised`` drops in half of its
trials: the thumb's torque caps the squeeze) is there for the BioTac's reaction latency. Left out:
the Allegro tripod on the ball (every controller held the same 5 of 6 trials) and the PA-10 joint
hold of the box (every controller dropped every trial), and ``twist``, which on two-contact holds
only the contacts' torsional friction resists (docs/results.md, "Disturbance calibration").
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from fingers_marl.agents.baselines import CONTROLLERS
from fingers_marl.errors import check_choice
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.spec.hands import get_hand_spec
from fingers_marl.spec.objects import OBJECTS

#: a cell is one ``centralised`` can hold when it holds at least this fraction of its trials (issue 17)
FEASIBLE_HOLD_RATE = 0.95
#: hold rates are compared in percentage points
POINTS_PER_UNIT = 100.0
#: the reaction latency is the BioTac's (the Allegro's and the PA-10's sensor), as in the paper
LATENCY_SENSOR = "biotac"
#: the controller of each figure (issue 17, "The main job")
LAW, RELEASE, HOLD, CENTRALISED, ORACLE = "slip", "release", "hold", "centralised", "oracle"
PRESSURE = "pressure"
#: the controllers that press on predicted slip, whose slide is compared with ``pressure``'s (issue 17)
SLIDE_LAWS = (LAW, RELEASE)
#: the arms of the comparison, in this order
SLIDE_CONTROLLERS = (*SLIDE_LAWS, PRESSURE)
#: the start grip (force over the least holding force) of a row that does not name one, and the
#: grip whose arm is labelled by its controller alone
DEFAULT_START_GRIP = TrialSpec.initial_force_ratio
#: the compared ``pressure`` arm's force may exceed a law's by this fraction and still count as equal
#: (0.02 N at the quick preset's 2.3 N, a tenth of the step between its quarter-grip arms)
EQUAL_FORCE_TOLERANCE = 0.01
#: the finest step between two start grips that :func:`next_start_grip` proposes
START_GRIP_STEP = 0.01
#: the row's field naming how a dropped object was lost (absent in rows of older sweeps)
FAILURE_MODE = "failure_mode"
#: the label of a dropped trial whose row names no failure mode
UNRECORDED_MODE = "not recorded"


@dataclass(frozen=True)
class SweepGrid:
    """One cross product of the sweep, as ``fingers-marl stabilize``'s flags give it."""

    hands: tuple[str, ...]
    finger_counts: tuple[int, ...]
    objects: tuple[str, ...]


@dataclass(frozen=True)
class Preset:
    """What each step of ``reproduce`` runs."""

    name: str
    quick_collection: bool  # collect --quick (one trial per pressure and object, 2 s surveys)
    #: evaluate-predictor --quick: its budget per fit (30 trees, 15 000 training rows), the budget
    #: the README's predictor figures are measured with; the grid is the preset's
    quick_evaluation: bool
    grids: tuple[SweepGrid, ...]
    humans: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: int
    seconds: float
    #: the predictor evaluation's horizons and classifiers (None: ``evaluate-predictor``'s own)
    evaluation_tau_f_frames: tuple[int, ...] | None = None
    evaluation_classifiers: tuple[str, ...] | None = None


#: every object of the paper (training and test objects alike)
OBJECTS_SWEPT = tuple(OBJECTS)
#: the controllers every preset sweeps: the law, its variants, the baselines and the two upper bounds
PRESET_CONTROLLERS = CONTROLLERS

#: the quick preset evaluates the predictors at the horizons the summary names (tau_f 0 and 10) and
#: the control loop's (2), with the two simplest learned classifiers and the spectral baseline:
#: 81 fits per sensor instead of the quick grid's 240 (its evaluate-predictor took 784 s of 1168)
QUICK_EVALUATION_TAU_F_FRAMES = (0, 2, 10)
QUICK_EVALUATION_CLASSIFIERS = ("logistic_regression", "random_forest", "spectral")

PRESETS: dict[str, Preset] = {
    "quick": Preset(
        "quick", quick_collection=True, quick_evaluation=True,
        grids=(SweepGrid(("wessling",), (2, 3), ("box", "can")), SweepGrid(("allegro",), (3,), ("box",))),
        humans=("tap", "push", "pull"), controllers=PRESET_CONTROLLERS, seeds=2, seconds=2.0,
        evaluation_tau_f_frames=QUICK_EVALUATION_TAU_F_FRAMES,
        evaluation_classifiers=QUICK_EVALUATION_CLASSIFIERS),
    "paper": Preset(
        "paper", quick_collection=False, quick_evaluation=True,
        grids=(SweepGrid(("allegro", "wessling", "pa10"), (1, 2, 3, 4, 5), OBJECTS_SWEPT),),
        humans=("none", "tap", "push", "pull", "twist", "random"), controllers=PRESET_CONTROLLERS, seeds=2,
        seconds=3.0),
}


def get_preset(name: str) -> Preset:
    check_choice("preset", name, PRESETS)
    return PRESETS[name]


# ------------------------------------------------------------------------------------------------
# The summary: a pure function of the sweep's rows


def _ran(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of trials that ran (not-built rows carry no figures)."""
    return [row for row in rows if row.get("success") is not None]


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _cell_key(row: dict[str, Any]) -> tuple[str, int, str]:
    return row["hand"], int(row["n_fingers"]), row["object_name"]


def _settled_margins(rows: list[dict[str, Any]]) -> list[float]:
    """Every finger's settled safety margin in the held trials of ``rows``."""
    return [float(m) for row in _ran(rows) if row["success"] for m in row.get("safety_margin") or []]


def _latencies_ms(rows: list[dict[str, Any]]) -> list[float]:
    return [float(v) for row in _ran(rows) for finger in row.get("reaction_latency_ms") or [] for v in finger]


def _failure_modes(rows: list[dict[str, Any]]) -> dict[str, int]:
    """How the dropped trials of ``rows`` lost the object, counted ("not recorded" for rows without it)."""
    modes = Counter(row.get(FAILURE_MODE) or UNRECORDED_MODE for row in _ran(rows) if not row["success"])
    return dict(sorted(modes.items()))


def figures_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of a set of trials (one cell of one controller, or every trial of a controller)."""
    ran = _ran(rows)
    per_profile: dict[str, list[bool]] = {}
    for row in ran:
        per_profile.setdefault(row["human"], []).append(bool(row["success"]))
    slid = [float(v) for row in ran for v in row.get("slip_distance_mm") or []]
    force = [float(v) for row in ran if row["success"] for v in row.get("settled_normal_force_n") or []]
    return {
        "trials": len(rows), "not_built": len(rows) - len(ran), "held": sum(bool(r["success"]) for r in ran),
        "hold_rate": float(np.mean([bool(r["success"]) for r in ran])) if ran else None,
        "hold_rate_by_profile": {p: float(np.mean(v)) for p, v in sorted(per_profile.items())},
        "safety_margin_median": _median(_settled_margins(rows)),
        "settled_force_mean_n": float(np.mean(force)) if force else None,
        "slip_distance_median_mm": _median(slid),
        "reaction_latency_median_ms": _median(_latencies_ms(rows)),
        "failure_modes": _failure_modes(rows),
    }


def _infeasible(cell: tuple[str, int, str], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A cell ``centralised`` does not hold, with what its trials measured when they dropped the
    object: how (the rows' failure modes) and under which disturbance profiles."""
    hand, n, object_name = cell
    ran = _ran(rows)
    dropped = [row for row in ran if not row["success"]]
    modes = _failure_modes(rows)
    profiles = dict(sorted(Counter(row["human"] for row in dropped).items()))
    if not rows:
        reason = "no centralised trial in the sweep for this cell"
    elif not ran:
        reason = f"none of its {len(rows)} centralised trials could be built"
    else:
        how = ", ".join(f"{mode} {count}" for mode, count in modes.items())
        under = ", ".join(f"{profile} {count}" for profile, count in profiles.items())
        reason = f"centralised dropped {len(dropped)} of {len(ran)} trials; how: {how}; under: {under}"
    return {"hand": hand, "n_fingers": n, "object": object_name,
            "centralised_hold_rate": float(np.mean([bool(r["success"]) for r in ran])) if ran else None,
            "failure_modes": modes, "dropped_by_profile": profiles, "reason": reason}


def _mean_gap_points(cells: dict[tuple, dict[str, Any]], feasible: list[tuple], upper: str) -> float | None:
    """Mean over the feasible cells of (``upper``'s hold rate - the law's), in points; cells either
    controller has no trial in are left out."""
    gaps = [cells[c][upper]["hold_rate"] - cells[c][LAW]["hold_rate"] for c in feasible
            if cells[c].get(upper, {}).get("hold_rate") is not None
            and cells[c].get(LAW, {}).get("hold_rate") is not None]
    return float(np.mean(gaps)) * POINTS_PER_UNIT if gaps else None


# ------------------------------------------------------------------------------------------------
# Slide at equal or lower force (module docstring)


#: an arm's ran rows by trial (:func:`_trial`)
ByTrial = dict[tuple, dict[str, Any]]


def _trial(row: dict[str, Any]) -> tuple:
    """The trial a row ran, whatever its controller and start grip: scene, disturbance, seed, length."""
    return (row["hand"], int(row["n_fingers"]), row["object_name"], row["human"], int(row["seed"]),
            row.get("seconds"))


def _start_grip(row: dict[str, Any]) -> float:
    return float(row.get("initial_force_ratio", DEFAULT_START_GRIP))


def arm_label(controller: str, start_grip: float) -> str:
    """``slip``, ``pressure``, ...; ``pressure@4x`` for a start grip other than the default."""
    return controller if start_grip == DEFAULT_START_GRIP else f"{controller}@{start_grip:g}x"


def _arms(rows: list[dict[str, Any]]) -> dict[tuple[str, float], ByTrial]:
    """The ran rows of ``slip``, ``release`` and ``pressure`` by arm (controller, start grip)."""
    arms: dict[tuple[str, float], ByTrial] = {}
    for row in _ran(rows):
        if row["controller"] in SLIDE_CONTROLLERS:
            arms.setdefault((row["controller"], _start_grip(row)), {})[_trial(row)] = row
    return dict(sorted(arms.items(), key=lambda arm: (SLIDE_CONTROLLERS.index(arm[0][0]), arm[0][1])))


#: the force each arm is judged at: every finger's mean over its whole episode; rows of sweeps
#: before session 24 keep only the settled force (the last ``settle_window_s``), taken for all rows
#: of a comparison when any row lacks the episode's
EPISODE_FORCE, SETTLED_FORCE = "mean_normal_force_n", "settled_normal_force_n"
FORCE_MEASURE_LABELS = {EPISODE_FORCE: "mean force over the episode", SETTLED_FORCE: "mean settled force"}


def force_measure(rows: list[dict[str, Any]]) -> str:
    """The row field the slide comparison reads forces from (:data:`EPISODE_FORCE` if every ran row
    of the compared controllers has it, else :data:`SETTLED_FORCE`)."""
    ran = [row for row in _ran(rows) if row["controller"] in SLIDE_CONTROLLERS]
    return EPISODE_FORCE if ran and all(EPISODE_FORCE in row for row in ran) else SETTLED_FORCE


def _slide_force(by_trial: ByTrial, trials: list[tuple], force_key: str) -> tuple[float | None, float | None]:
    """The median slide (mm) and the mean force (N, row field ``force_key``) of every finger of
    ``trials``."""
    slid = [float(v) for t in trials for v in by_trial[t].get("slip_distance_mm") or []]
    force = [float(v) for t in trials for v in by_trial[t].get(force_key) or []]
    return _median(slid), (float(np.mean(force)) if force else None)


def slide_arms(rows: list[dict[str, Any]], force_key: str | None = None) -> list[dict[str, Any]]:
    """Per arm of ``slip``, ``release`` and ``pressure``: its trials that ran, their fingers' mean
    force (row field ``force_key``, by default :func:`force_measure`'s) and median slide."""
    out, force_key = [], force_key or force_measure(rows)
    for (controller, grip), by_trial in _arms(rows).items():
        slide, force = _slide_force(by_trial, list(by_trial), force_key)
        out.append({"arm": arm_label(controller, grip), "controller": controller, "start_grip": grip,
                    "trials": len(by_trial), "force_mean_n": force, "slide_median_mm": slide})
    return out


def _paired(law: ByTrial, arm: ByTrial, grip: float, force_key: str) -> dict[str, Any] | None:
    """The law against one ``pressure`` arm on the trials both ran (None: no such trial with figures)."""
    shared = sorted(set(law) & set(arm), key=repr)
    slide, force = _slide_force(law, shared, force_key)
    arm_slide, arm_force = _slide_force(arm, shared, force_key)
    if None in (slide, force, arm_slide, arm_force):
        return None
    return {"pressure_arm": arm_label(PRESSURE, grip), "trials": len(shared),
            "force_mean_n": force, "slide_median_mm": slide,
            "pressure_force_mean_n": arm_force, "pressure_slide_median_mm": arm_slide,
            "pressure_force_over_law": arm_force / force, "slides_less": slide < arm_slide,
            "trials_slid_less": sum(_mean_slide_mm(law[t]) < _mean_slide_mm(arm[t]) for t in shared)}


def _mean_slide_mm(row: dict[str, Any]) -> float:
    """A trial's slide: the mean over its fingers."""
    return float(np.mean(row["slip_distance_mm"]))


def _pairings(rows: list[dict[str, Any]], force_key: str
              ) -> tuple[dict[float, ByTrial], dict[str, tuple[ByTrial, dict[float, dict[str, Any]]]]]:
    """The ``pressure`` arms by start grip, and per law its trials with its pairing against each of
    those arms (by grip, in the arms' order; :func:`_paired`, arms without a shared trial left out)."""
    arms = _arms(rows)
    pressure = {grip: by_trial for (c, grip), by_trial in arms.items() if c == PRESSURE}
    pairings = {}
    for law in SLIDE_LAWS:
        mine = arms.get((law, DEFAULT_START_GRIP), {})
        pairings[law] = (mine, {grip: p for grip, arm in pressure.items()
                                if (p := _paired(mine, arm, grip, force_key)) is not None})
    return pressure, pairings


def slide_at_equal_force(rows: list[dict[str, Any]], force_key: str | None = None
                         ) -> tuple[bool | None, dict[str, dict[str, Any] | None], str | None]:
    """The figure (``slip`` and ``release`` both slide less), the comparisons it rests on (for each
    law, with the ``pressure`` arm of the lowest mean force at or above its own on the trials both
    ran; None where no arm reaches it) and why the figure is None (None when it is not). The forces
    are row field ``force_key`` (by default :func:`force_measure`'s)."""
    pressure, pairings = _pairings(rows, force_key or force_measure(rows))
    comparisons: dict[str, dict[str, Any] | None] = {}
    reasons = []
    for law, (mine, by_grip) in pairings.items():
        paired = list(by_grip.values())
        reached = [p for p in paired if p["pressure_force_mean_n"] >= p["force_mean_n"]]
        comparisons[law] = min(reached, key=lambda p: p["pressure_force_mean_n"]) if reached else None
        if not mine:
            reasons.append(f"no {law!r} trial ran in the sweep")
        elif not pressure:
            reasons.append(f"no {PRESSURE!r} trial ran in the sweep")
        elif not paired:
            reasons.append(f"no trial that both {law!r} and {PRESSURE!r} ran")
        elif not reached:
            below = ", ".join(f"{p['pressure_arm']} {p['pressure_force_mean_n']:.2f} N against "
                              f"{p['force_mean_n']:.2f} N on {p['trials']} trials" for p in paired)
            reasons.append(f"every {PRESSURE!r} arm presses less than {law!r} ({below})")
    if any(reason.startswith("every") for reason in reasons):
        reasons.append("benchmarks/equal_force_slide.py runs 'pressure' with raised start grips")
    if reasons:
        return None, comparisons, "; ".join(dict.fromkeys(reasons))  # each reason once
    return all(c["slides_less"] for c in comparisons.values()), comparisons, None


def next_start_grip(rows: list[dict[str, Any]], tolerance: float = EQUAL_FORCE_TOLERANCE,
                    force_key: str | None = None) -> float | None:
    """A start grip for a new ``pressure`` arm that brings a law's comparison nearer equal force, or
    None when every law's compared arm presses within ``tolerance`` of it (or none can be brought
    nearer). For the first law (``slip``, then ``release``) whose compared arm presses more than
    ``1 + tolerance`` times its force and that has an arm below its force: the grip the straight line
    through those two arms' (grip, force) gives for ``1 + tolerance / 2`` times the law's force,
    rounded to :data:`START_GRIP_STEP` and kept strictly between the two grips (None for that law
    when no step lies between them)."""
    _, pairings = _pairings(rows, force_key or force_measure(rows))
    for _, paired in pairings.values():
        above = [(p["pressure_force_mean_n"], grip, p["force_mean_n"]) for grip, p in paired.items()
                 if p["pressure_force_mean_n"] >= p["force_mean_n"]]
        below = [(p["pressure_force_mean_n"], grip) for grip, p in paired.items()
                 if p["pressure_force_mean_n"] < p["force_mean_n"]]
        if not above or not below:
            continue
        (force_above, grip_above, law_force), (force_below, grip_below) = min(above), max(below)
        # the steps strictly between the two grips (the small margin: grips are decimals in floats)
        first, last = (math.floor(grip_below / START_GRIP_STEP + 1e-9) + 1,
                       math.ceil(grip_above / START_GRIP_STEP - 1e-9) - 1)
        if force_above <= law_force * (1 + tolerance) or first > last:
            continue
        target = law_force * (1 + tolerance / 2)
        grip = grip_below + (target - force_below) * (grip_above - grip_below) / (force_above - force_below)
        return round(min(max(round(grip / START_GRIP_STEP), first), last) * START_GRIP_STEP, 10)
    return None


def summarize_run(rows: list[dict[str, Any]], wall_s: float | None) -> dict[str, Any]:
    """The issue's figures from a sweep's rows (module docstring): every key present, None with its
    reason under ``why`` where the rows cannot give it (a controller not swept, no feasible cell)."""
    by_cell: dict[tuple, dict[str, list[dict[str, Any]]]] = {}
    for row in rows:
        by_cell.setdefault(_cell_key(row), {}).setdefault(row["controller"], []).append(row)
    cells = {cell: {c: figures_of(members) for c, members in mine.items()} for cell, mine in by_cell.items()}
    feasible = [cell for cell, mine in sorted(cells.items())
                if (mine.get(CENTRALISED, {}).get("hold_rate") or 0.0) >= FEASIBLE_HOLD_RATE]
    infeasible = [_infeasible(cell, by_cell[cell].get(CENTRALISED, [])) for cell in sorted(cells)
                  if cell not in feasible]
    law_rates, hold_rates = ([cells[c][name]["hold_rate"] for c in feasible
                              if cells[c].get(name, {}).get("hold_rate") is not None] for name in (LAW, HOLD))
    controller_rows = {c: [r for r in rows if r["controller"] == c] for c in CONTROLLERS}
    at_rest = _settled_margins(controller_rows[LAW] + controller_rows[RELEASE])
    biotac = [r for r in controller_rows[LAW] if _sensor(r["hand"]) == LATENCY_SENSOR]
    measure = force_measure(rows)
    arms = slide_arms(rows, measure)
    slides_less, comparisons, unequal = slide_at_equal_force(rows, measure)
    summary = {
        "wall_s": None if wall_s is None else round(float(wall_s), 1),
        "hold_rate_min": min(law_rates) if law_rates else None,
        "hold_rate_hold": float(np.mean(hold_rates)) if hold_rates else None,
        "hold_rate_gap_to_centralised": _mean_gap_points(cells, feasible, CENTRALISED),
        "hold_rate_gap_to_oracle": _mean_gap_points(cells, feasible, ORACLE),
        "safety_margin_median_release": _median(_settled_margins(controller_rows[RELEASE])),
        "safety_margin_min_at_rest": min(at_rest) if at_rest else None,
        "reaction_latency_median_ms": _median(_latencies_ms(biotac)),
        "slide_median_mm": {a["arm"]: a["slide_median_mm"] for a in arms},
        "slide_force_mean_n": {a["arm"]: a["force_mean_n"] for a in arms},
        "slide_force_measure": measure,
        "slide_less_at_equal_force": slides_less,
        "slide_at_equal_force": comparisons,
        "feasible_cells": len(feasible),
        "cells": [{"hand": h, "n_fingers": n, "object": o, "controller": c, **figures}
                  for (h, n, o), mine in sorted(cells.items()) for c, figures in sorted(mine.items())],
        "infeasible": infeasible,
    }
    summary["why"] = _why(summary, controller_rows, bool(cells), biotac)
    if unequal:
        summary["why"]["slide_less_at_equal_force"] = unequal
    return summary


def _why(summary: dict[str, Any], controller_rows: dict[str, list[dict[str, Any]]], any_cell: bool,
         biotac: list[dict[str, Any]]) -> dict[str, str]:
    """For each figure that is None, why the rows cannot give it."""
    def missing(controller: str) -> str | None:
        if not _ran(controller_rows[controller]):
            return f"no {controller!r} trial ran in the sweep"
        return None

    no_feasible = (missing(CENTRALISED) or ("the sweep has no cell" if not any_cell else
                   f"no cell that 'centralised' holds in >= {FEASIBLE_HOLD_RATE:.0%} of its trials"))
    reasons = {
        "wall_s": "not timed",
        "hold_rate_min": missing(LAW) or no_feasible,
        "hold_rate_hold": missing(HOLD) or no_feasible,
        "hold_rate_gap_to_centralised": missing(LAW) or no_feasible,
        "hold_rate_gap_to_oracle": missing(ORACLE) or missing(LAW) or no_feasible,
        "safety_margin_median_release": missing(RELEASE) or "no 'release' trial held the object",
        "safety_margin_min_at_rest": "no 'slip' or 'release' trial held the object",
        "reaction_latency_median_ms": (f"no 'slip' trial on a {LATENCY_SENSOR} hand" if not _ran(biotac)
                                       else "no finger of a 'slip' trial on a BioTac hand reacted to a slip"),
    }
    return {key: reason for key, reason in reasons.items() if summary[key] is None}


def _sensor(hand: str) -> str:
    return get_hand_spec(hand).fingers[0].tip.sensor
