"""The read-out text and plot series, without a server: a hand-built tick and
hand-picked loop figures, against the exact markdown they must give."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from app import readouts
from app.readouts import LoopNumbers, RecordingNumbers


def hand_built_tick(**changes):
    """A tick with round numbers: tip error 0.5 mm (a 3-4-5 triangle)."""
    fields = dict(
        t=1.25,
        tip_true=np.array([0.0, 0.0, 0.1]),
        target=np.array([0.02, -0.0105, 0.09]),
        tip_est=np.array([0.0003, 0.0004, 0.1]),
        tip_sigma=0.00025,
        windowed_nis=2.5,
        converged=True,
        clearance_true=0.0123,
        collision=False,
        observability_cond=12.34,
        q_true=np.array([0.1, 0.0995, 0.10125]),
        q_est=np.array([0.1001, 0.0994, 0.1012]),
        u=np.array([0.0015, -0.002, 0.0]),
        saturated=False,
        plan=SimpleNamespace(status="ok"),
    )
    fields.update(changes)
    return SimpleNamespace(**fields)


LOOP = LoopNumbers(rate_hz=39.96, target_hz=40.0, step_ms=1.234, scene_ms=0.5, worst_ms=12.34, late_ticks=3)


def test_duration_in_seconds_then_minutes():
    assert readouts.duration(42.04) == "42.0 s"
    assert readouts.duration(59.94) == "59.9 s"
    assert readouts.duration(600.0) == "10 min 0 s"
    assert readouts.duration(75.6) == "1 min 16 s"


def test_header_says_scenario_planner_and_state():
    assert readouts.header("circle", "safe", False) == "**circle** · planner `safe` · running"
    assert readouts.header("circle", "none", True) == "**circle** · planner `none` · paused"


def test_readouts_before_the_first_tick_show_the_loop_only():
    text = readouts.readout_markdown("HEAD", LOOP)
    assert text == "\n".join([
        "HEAD",
        "",
        "| | |",
        "|---|---|",
        "| loop | 40.0 Hz (target 40) |",
        "| tick time | step 1.23 ms, scene 0.50 ms, worst 12.3 ms |",
        "| late ticks | 3 |",
    ])


def test_readouts_of_a_hand_built_tick():
    tick = hand_built_tick()
    info = [(np.array([0.045, -0.035, 0.06]), 0.005, "scripted"), (np.array([0.0, 0.0204, 0.1]), 0.01, "dragged")]
    rows = readouts.obstacle_rows([3, 7], info)
    text = readouts.readout_markdown("HEAD", LOOP, tick, 4, rows, RecordingNumbers(75.6, 600.0, 2_345_678))
    assert text.split("\n")[7:] == [
        "| t | 1.25 s |",
        "| tip estimation error | 0.500 mm (σ 0.250 mm) |",
        "| NIS (windowed) | 2.50 · converged |",
        "| clearance | 12.3 mm |",
        "| collisions | 4 ticks |",
        "| observability cond | 12.3 |",
        "| tendons true (mm) | 100.00, 99.50, 101.25 |",
        "| tendons est. (mm) | 100.10, 99.40, 101.20 |",
        "| speeds (mm/s) | +1.50, -2.00, +0.00 |",
        "| target | (20.0, -10.5, 90.0) mm |",
        "| tip (true) | (0.0, 0.0, 100.0) mm |",
        "| planner | heading for the target |",
        "| obstacle 3 | scripted, (45, -35, 60) mm |",
        "| obstacle 7 | dragged, (0, 20, 100) mm |",
        "| recording | 1 min 16 s of at most 10 min 0 s, 2.3 MB written |",
    ]


def test_a_tick_without_nis_or_obstacles_and_in_collision():
    tick = hand_built_tick(windowed_nis=None, converged=False, clearance_true=None, collision=True, saturated=True)
    rows = readouts.tick_rows(tick, 1)
    assert rows[2] == "| NIS (windowed) | – · not converged |"
    assert rows[3] == "| clearance | – |"
    assert rows[4] == "| collisions | **NOW** · 1 ticks |"
    assert rows[8] == "| speeds (mm/s) | +1.50, -2.00, +0.00 (saturated) |"


def test_history_and_plot_series_in_mm():
    ticks = [hand_built_tick(t=0.025 * k, clearance_true=None if k == 1 else 0.001 * k) for k in range(9)]
    rows = [readouts.history_row(tick) for tick in ticks]
    assert rows[2].tip_error_mm == pytest.approx(0.5, rel=1e-12)
    assert rows[2].clearance_mm == pytest.approx(2.0, rel=1e-12) and np.isnan(rows[1].clearance_mm)
    assert rows[0].q_true_mm == pytest.approx((100.0, 99.5, 101.25), rel=1e-12)
    t, err, clear, q_true, q_est = readouts.plot_series(rows, every=4)
    np.testing.assert_allclose(t, [0.0, 0.1, 0.2])  # rows 0, 4, 8
    np.testing.assert_allclose(clear, [0.0, 4.0, 8.0])
    np.testing.assert_allclose(err, [0.5, 0.5, 0.5])
    assert len(q_true) == len(q_est) == 3
    np.testing.assert_allclose(q_est[1], [99.4, 99.4, 99.4])


def test_the_planners_status_in_plain_words():
    words = readouts.planner_words
    assert words("ok") == "heading for the target"
    assert words("ok: length limits") == "heading for the target (at a tendon length limit)"
    assert words("filtered") == "steering around an obstacle"
    assert words("filtered: barrier relaxed by 11.76 mm/s") == "steering around an obstacle"
    assert words("fallback: QP failed (x); stepping along the worst barrier's gradient") == (
        "backing away from the nearest obstacle (safety fallback)"
    )
    assert words("hold: estimate not converged") == "holding still until the estimate converges"
    assert words("hold: estimate not finite") == "holding still: the estimate is lost"
    assert words("stopped: planner failed") == "stopped: the planner failed"
    assert words("something new") == "something new"  # unknown: shown as it is
    assert words("okay") == "okay"  # a prefix only counts at a word's end


def test_key_readouts_in_mm_with_target_and_tip():
    assert readouts.key_readouts(None) == "waiting for the first tick"
    text = readouts.key_readouts(hand_built_tick(), duration_s=16.0)
    assert text == (
        "t = 1.25 s of 16.0 s · tip error 0.50 mm · clearance 12.3 mm  \n"
        "target (20.0, -10.5, 90.0) mm · tip (0.0, 0.0, 100.0) mm"
    )
    hit = readouts.key_readouts(hand_built_tick(clearance_true=None, collision=True, target=None))
    assert hit == (
        "t = 1.25 s · tip error 0.50 mm · clearance – · **COLLISION**  \ntarget none · tip (0.0, 0.0, 100.0) mm"
    )


def test_clearance_is_clamped_to_its_range_and_has_zero_and_margin_lines():
    lo, hi = readouts.CLEARANCE_RANGE_MM
    assert (lo, hi) == (-20.0, 60.0)
    ticks = [hand_built_tick(t=0.1 * k, clearance_true=c) for k, c in enumerate((3.8, 0.0305, -0.5, None))]
    t, _, clear, _, _ = readouts.plot_series([readouts.history_row(x) for x in ticks], every=1)
    np.testing.assert_allclose(clear[:3], [60.0, 30.5, -20.0])  # 3.8 m and -0.5 m clamped, 30.5 mm kept
    assert np.isnan(clear[3])  # no obstacle: stays a gap
    zero, margin = readouts.clearance_lines(t, 1.5)
    np.testing.assert_array_equal(zero, [0.0] * 4)
    np.testing.assert_array_equal(margin, [1.5] * 4)
