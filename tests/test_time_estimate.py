"""RunTimeEstimate: one honest line, once, from the rate of the first timed updates."""

import doctest

import pytest

from torchrl_mtc.training import RunTimeEstimate, time_estimate


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_estimate_waits_for_its_updates_then_speaks_once():
    clock = _Clock()
    estimate = RunTimeEstimate(total_frames=1_000_000, after_updates=300, clock=clock)
    # the random-frame phase is fast and does not count
    assert estimate.observe(frames=5_000, updates=0) is None
    clock.now = 10.0
    assert estimate.observe(frames=5_001, updates=1) is None  # the clock starts here
    clock.now = 100.0
    assert estimate.observe(frames=5_200, updates=200) is None
    clock.now = 160.0
    message = estimate.observe(frames=5_301, updates=301)
    # 300 updates and 300 frames in 150 s: 2 frames/s, 994,699 frames left, 5.8 days
    assert message == (
        "time estimate: 300 updates in 2.5 minutes (2.0 updates/s, 2.0 frames/s); the remaining 994,699 "
        "frames take about 5.8 days at this rate, evaluations aside"
    )
    assert estimate.observe(frames=5_400, updates=400) is None


def test_a_finished_budget_needs_no_time():
    clock = _Clock()
    estimate = RunTimeEstimate(total_frames=100, after_updates=1, clock=clock)
    estimate.observe(frames=99, updates=1)
    clock.now = 1.0
    assert "the remaining 0 frames take about 0 seconds" in estimate.observe(frames=100, updates=2)


@pytest.mark.parametrize("after", [0, -3, 2.5])
def test_after_updates_must_be_a_positive_integer(after):
    with pytest.raises(ValueError, match=rf"after_updates must be an integer >= 1, got {after!r}"):
        RunTimeEstimate(total_frames=10, after_updates=after)


def test_the_docstring_example_runs():
    assert doctest.testmod(time_estimate).failed == 0
