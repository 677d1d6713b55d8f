"""benchmarks/predictor_accuracy.py judges each target only where the data has its figure: a figure
the summary leaves out (``omitted``, with why) is not measurable, never a KeyError or a pass."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from fingers_marl.evaluation.predictor_eval import _headline

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "predictor_accuracy.py"


def _benchmark():
    spec = importlib.util.spec_from_file_location("predictor_accuracy", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(macro_f1: float, slip_f1: float, support: list[int]) -> dict:
    return {"macro_f1": macro_f1, "balanced_accuracy": macro_f1, "n_test_per_class": support,
            "f1_no_contact": 1.0, "f1_contact": macro_f1, "f1_slip": slip_f1}


def test_every_figure_measured_and_met_meets_the_targets():
    summary = _headline({0: _row(0.9, 0.8, [5, 5, 5]), 10: _row(0.9, 0.75, [5, 5, 5])}, {0: 0.5, 10: 0.5})
    assert _benchmark().meets(summary) == {
        "met": True, "not_measurable": {},
        "per_target": {"macro_f1_tau0": True, "slip_f1_tau10": True, "beats_spectral_all_horizons": True}}


def test_a_measured_figure_below_its_target_fails():
    summary = _headline({0: _row(0.9, 0.8, [5, 5, 5]), 10: _row(0.9, 0.6, [5, 5, 5])}, {0: 0.5, 10: 0.5})
    verdict = _benchmark().meets(summary)
    assert verdict["met"] is False and verdict["per_target"]["slip_f1_tau10"] is False


def test_figures_the_data_cannot_support_are_not_measurable_with_why():
    # a real recording: no held-out frame labelled slip at tau_f 10, no Pac for the spectral baseline
    summary = _headline({0: _row(0.9, 0.0, [0, 5, 5]), 10: _row(0.9, 0.0, [5, 5, 0])}, {})
    assert "slip_f1_tau10" not in summary and "beats_spectral_all_horizons" not in summary
    verdict = _benchmark().meets(summary)
    assert verdict["met"] is None  # not a pass: two of the three could not be measured
    assert verdict["per_target"] == {"macro_f1_tau0": True}
    assert verdict["not_measurable"] == {
        "slip_f1_tau10": "no held-out frame is labelled slip",
        "beats_spectral_all_horizons": summary["omitted"]["beats_spectral_all_horizons"]}


def test_a_failed_target_outweighs_one_not_measurable():
    summary = _headline({0: _row(0.5, 0.0, [5, 5, 5])}, {0: 0.6})
    verdict = _benchmark().meets(summary)
    assert verdict["met"] is False
    assert verdict["per_target"] == {"macro_f1_tau0": False, "beats_spectral_all_horizons": False}
    assert "tau_f = 10 was not evaluated" in verdict["not_measurable"]["slip_f1_tau10"]


def test_a_figure_missing_without_a_reason_is_named_not_passed():
    verdict = _benchmark().meets({"macro_f1_tau0": 0.9, "beats_spectral_all_horizons": True})
    assert verdict["met"] is None
    assert verdict["not_measurable"] == {
        "slip_f1_tau10": "the summary neither gives this figure nor says why"}
