"""The noise estimate's report section (lt_graph.report.noise): the speed schedule's scales in the table, in the
unit they are, and in a figure of their own."""

from __future__ import annotations

from lt_graph.graph.noise_estimation import NoiseEstimate
from lt_graph.models.noise import NoiseModel
from lt_graph.report.html import Report
from lt_graph.report.noise import noise_section
from lt_graph.types import ParameterEstimate


def _estimate(parameters):
    return NoiseEstimate(NoiseModel(), parameters, {}, [{"largest_move_sigma": 1.0}], ["a note"], 1.0)


def test_speed_scales_get_a_row_each_and_a_figure():
    report = Report("t")
    noise_section(report, _estimate([
        ParameterEstimate("motion.psd.ca", 2.0, 0.1),
        ParameterEstimate("motion.speed_scale.below_1mm_s", 0.0012, 0.0003),
        ParameterEstimate("motion.speed_scale.1_10mm_s", 0.19, None, reason="not matched: its held-out NIS hardly moved with its density"),
        ParameterEstimate("motion.speed_scale.above_100mm_s", 0.6, 0.05)]), "log")
    html = report.render()
    assert "motion.speed_scale.below_1mm_s" in html and "x each mode&#x27;s density" in html
    assert "Motion densities scheduled by speed" not in html  # the title is inside the picture
    assert html.count("<img") == 1 and "matched to its own held-out readings" in html


def test_no_figure_without_the_schedule():
    report = Report("t")
    noise_section(report, _estimate([ParameterEstimate("motion.psd.ca", 2.0, 0.1)]), "log")
    assert "<img" not in report.render()
