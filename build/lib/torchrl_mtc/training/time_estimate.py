"""How long a whole run takes, from the rate of its first updates.

A progress bar's ETA during the random-frame phase extrapolates collection alone, which is
hundreds of times faster than collection with updates (the paper's finger_spin on a 2-core CPU:
37 minutes by the bar, about six days in fact). :class:`RunTimeEstimate` waits for the first
``after_updates`` updates and then says once what the rest will take at their rate.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("hours", 3600.0), ("minutes", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} seconds"


class RunTimeEstimate:
    """Measures frames and updates per second from the first update on; one message, once.

    Args:
        total_frames: the run's frame budget.
        after_updates: how many updates to time before estimating (an integer >= 1).
        clock: seconds as a float (``time.monotonic``; a test may pass its own).

    Examples:
        >>> clock = iter([0.0, 100.0]).__next__
        >>> estimate = RunTimeEstimate(total_frames=10_000, after_updates=200, clock=clock)
        >>> estimate.observe(frames=5_000, updates=1)  # the first update starts the clock
        >>> print(estimate.observe(frames=5_200, updates=201))
        time estimate: 200 updates in 100 seconds (2.0 updates/s, 2.0 frames/s); the remaining 4,800 frames take about 40.0 minutes at this rate, evaluations aside
    """

    def __init__(self, total_frames: int, after_updates: int = 300, clock: Callable[[], float] = time.monotonic):
        if not isinstance(after_updates, int) or after_updates < 1:
            raise ValueError(f"after_updates must be an integer >= 1, got {after_updates!r}.")
        self.total_frames = total_frames
        self.after_updates = after_updates
        self._clock = clock
        self._start: tuple[float, int, int] | None = None
        self.done = False

    def observe(self, frames: int, updates: int) -> str | None:
        """Call after each batch; returns the estimate once, when ``after_updates`` have been timed."""
        if self.done or updates == 0:
            return None
        if self._start is None:
            self._start = (self._clock(), frames, updates)
            return None
        start_time, start_frames, start_updates = self._start
        timed = updates - start_updates
        if timed < self.after_updates:
            return None
        self.done = True
        elapsed = max(self._clock() - start_time, 1e-9)
        frame_rate, update_rate = (frames - start_frames) / elapsed, timed / elapsed
        remaining = max(self.total_frames - frames, 0)
        rest = _duration(remaining / frame_rate) if frame_rate > 0 else "an unknown time"
        return (
            f"time estimate: {timed} updates in {_duration(elapsed)} ({update_rate:.1f} updates/s, "
            f"{frame_rate:.1f} frames/s); the remaining {remaining:,} frames take about {rest} at this "
            "rate, evaluations aside"
        )
