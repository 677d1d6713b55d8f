"""Slide at equal or lower force: ``slip`` and ``release`` against ``pressure`` at raised start grips.

Issue 17's figure "``slip`` and ``release`` slide less than ``pressure`` at equal or lower mean
force", judged as ``fingers_marl.evaluation.reproduce`` says ("Slide at equal or lower force"). The
quick preset's sweep holds ``pressure`` at the default start grip (1.3 times the least holding force:
its PID holds the grounded Pdc it starts with), about half the force the law presses to, so its rows
cannot give the figure. This runs the quick preset's trials (cells, disturbance profiles, seeds,
length) for ``slip``, ``release`` and ``pressure`` at the default grip, and for ``pressure`` at each
``--grips`` start grip too, in one sweep of this code, and compares each law with the ``pressure``
arm of the lowest mean force at or above its own, on the same trials (each finger's force over the
whole episode; the same comparison at the settled force, the last 0.5 s, under ``at_settled_force``).
Then, while a law's compared arm presses more than ``--force-tolerance`` (default 1 %) above its
force, it runs ``pressure`` at the start grip that ``next_start_grip`` interpolates between the arms
that bracket that force, at most ``--refinements`` times (default 6): a fixed grip's slide falls
steeply with its force, so an arm 7 % stronger than the law is no comparison at equal force.

    python benchmarks/equal_force_slide.py --models DATA_DIR/models [--grips 2 2.25 2.5 ...]
        [--force-tolerance 0.01] [--refinements 6] [--results FILE] [--workers 2] [--hands H ...]
        [--humans P ...] [--seeds N] [--seconds S]

Without ``--models`` only the ``pressure`` arms run (the figure is then None, with why). ``--results``
keeps the trials in a file a rerun resumes (default: a temporary file). That file has several
``pressure`` arms: read it with ``slide_arms`` / ``slide_at_equal_force``, not ``fingers-marl report``
(whose per-controller tables pool a controller's rows).

Prints each arm's trials, mean settled force and median slide, then a final JSON line with
``slide_less_at_equal_force`` (None where no ``pressure`` arm reaches a law's force), ``why``,
``slide_at_equal_force`` (per law: the arm compared, its and the law's force and slide on the trials
both ran, how much more the arm pressed, and in how many of them the law slid less), ``arms``,
``refined_grips`` (the start grips the refinement added, in order), ``trials``, ``not_built``,
``wall_s`` and the load averages before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from fingers_marl.agents.humans import DISTURBANCE_PROFILES
from fingers_marl.agents.predictors import code_version
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.reproduce import (
    DEFAULT_START_GRIP,
    EQUAL_FORCE_TOLERANCE,
    FORCE_MEASURE_LABELS,
    PRESSURE,
    SETTLED_FORCE,
    SLIDE_LAWS,
    force_measure,
    get_preset,
    next_start_grip,
    slide_arms,
    slide_at_equal_force,
)
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.evaluation.sweep import NOT_BUILT, sweep, sweep_specs

#: the raised start grips (force over the least holding force) run by default: the sweep's pressure
#: arm presses about half the law's settled force at 1.3, so up to about four times that; the laws'
#: force over the episode lies between the 2x and 3x arms, where the fixed grip's slide falls from
#: 1.9 to 0.02 mm (docs/results.md, "Slide at equal or lower force", session 24), so that stretch in
#: quarter steps
DEFAULT_GRIPS = (2.0, 2.25, 2.5, 2.75, 3.0, 4.0, 5.0)


def _grip(text: str) -> float:
    value = float(text)
    if not value > 1.0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; a start grip is a force over the least "
                                         "holding force and must exceed 1 (a grip that holds)")
    return value


def _integer(minimum: int):
    """An argparse type: an integer of at least ``minimum``."""
    def parse(text: str) -> int:
        value = int(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be an integer >= {minimum}")
        return value
    parse.__name__ = "integer"  # argparse names the type in its message for a non-number
    return parse


def _seconds(text: str) -> float:
    value = float(text)
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be a finite time in seconds > 0")
    return value


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 < value < 1.0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be a fraction between 0 and 1")
    return value


def raised(specs: list[TrialSpec], grip: float) -> list[TrialSpec]:
    """The default ``pressure`` trials of ``specs`` again at start grip ``grip``."""
    return [replace(spec, initial_force_ratio=grip) for spec in specs
            if spec.controller == PRESSURE and spec.initial_force_ratio == DEFAULT_START_GRIP]


def specs_of(args: argparse.Namespace) -> list[TrialSpec]:
    """The quick preset's trials (narrowed by the flags) for the laws (with ``--models``) and the
    default ``pressure``, and ``pressure`` again at each raised grip."""
    preset = get_preset("quick")
    controllers = [*SLIDE_LAWS, PRESSURE] if args.models else [PRESSURE]
    base = [spec for g in preset.grids
            for spec in sweep_specs(hands=[h for h in g.hands if not args.hands or h in args.hands],
                                    finger_counts=g.finger_counts, objects=g.objects,
                                    humans=args.humans or preset.humans,
                                    seeds=range(args.seeds or preset.seeds), controllers=controllers,
                                    seconds=args.seconds or preset.seconds)]
    return base + [spec for grip in args.grips if grip != DEFAULT_START_GRIP for spec in raised(base, grip)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=None, help="DATA_DIR/models of `fingers-marl train` (for slip, "
                        "release); without it only the pressure arms run")
    parser.add_argument("--grips", type=_grip, nargs="+", default=list(DEFAULT_GRIPS),
                        help="pressure's raised start grips, force over the least holding force")
    parser.add_argument("--force-tolerance", type=_fraction, default=EQUAL_FORCE_TOLERANCE,
                        help="how far above a law's force its compared arm may press (default 0.01)")
    parser.add_argument("--refinements", type=_integer(0), default=6,
                        help="at most this many arms added between the bracketing ones (default 6)")
    parser.add_argument("--results", default=None,
                        help="the trials' results file (resumed; default: a temporary one)")
    parser.add_argument("--workers", type=_integer(1), default=None, help="processes (default: every core)")
    parser.add_argument("--hands", nargs="+", choices=("allegro", "wessling"), default=None,
                        help="only the preset's cells of these hands")
    parser.add_argument("--humans", nargs="+", choices=DISTURBANCE_PROFILES, default=None,
                        help="disturbance profiles (default the preset's)")
    parser.add_argument("--seeds", type=_integer(1), default=None, help="seeds (default the preset's)")
    parser.add_argument("--seconds", type=_seconds, default=None, help="trial length (default the preset's)")
    args = parser.parse_args()
    specs = specs_of(args)
    load_before, started = os.getloadavg()[0], time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(args.results) if args.results else Path(scratch) / "results.jsonl"
        refined: list[float] = []
        try:
            rows = sweep(specs, path, args.models, workers=args.workers)
            while len(refined) < args.refinements:
                grip = next_start_grip(rows, args.force_tolerance)
                if grip is None or grip in refined or grip in args.grips:
                    break
                print(f"refining: pressure@{grip:g}x, between the arms around a law's force", flush=True)
                refined.append(grip)
                specs += raised(specs, grip)
                rows = sweep(specs, path, args.models, workers=args.workers)
        except FingersMarlError as error:  # a missing or damaged model, a results file in use
            parser.error(str(error))
    wall = time.perf_counter() - started
    measure = force_measure(rows)
    arms = slide_arms(rows, measure)
    for arm in arms:
        print(f"{arm['arm']}: {arm['trials']} trials, {FORCE_MEASURE_LABELS[measure]} "
              f"{arm['force_mean_n']:.2f} N, median slide {arm['slide_median_mm']:.2f} mm", flush=True)
    figure, comparisons, why = slide_at_equal_force(rows, measure)
    # beside it, the same comparison at the settled force (the last 0.5 s), the measure before session 24
    settled_figure, settled_comparisons, settled_why = slide_at_equal_force(rows, SETTLED_FORCE)
    print(json.dumps({"slide_less_at_equal_force": figure, "why": why, "slide_at_equal_force": comparisons,
                      "force_measure": measure, "arms": arms,
                      "at_settled_force": {"slide_less_at_equal_force": settled_figure, "why": settled_why,
                                           "slide_at_equal_force": settled_comparisons,
                                           "arms": slide_arms(rows, SETTLED_FORCE)},
                      "refined_grips": refined, "force_tolerance": args.force_tolerance, "trials": len(specs),
                      "not_built": sum(row["status"] == NOT_BUILT for row in rows), "wall_s": round(wall, 1),
                      "workers": args.workers, "code_version": code_version(),
                      "load_average_before": round(load_before, 2),
                      "load_average_after": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
