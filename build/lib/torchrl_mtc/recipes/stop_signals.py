"""Ctrl-C (SIGINT) and SIGTERM as ``mtc_sac.py`` takes them: stop at the next safe point.

The first signal only asks the training loop to stop; the loop finishes its batch, checkpoints
and exits with ``128 + signal`` (130 for SIGINT, 143 for SIGTERM). A second signal exits at
once: the run's environment workers are killed and the run resumes from its last checkpoint.
The workers never see either signal (a terminal sends Ctrl-C to every process of its
foreground group, SLURM sends SIGTERM to every process of a job): they are started with both
blocked, and stop when the run closes them.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Records the first SIGINT or SIGTERM; a second one calls ``on_second`` and exits at once.

    Args:
        on_second: called with the signal's number before the process exits on a second
            signal (to say where the run resumes from).
    """

    def __init__(self, on_second: Callable[[int], None] | None = None) -> None:
        self.signal: int | None = None
        self.on_second = on_second
        for number in STOP_SIGNALS:
            signal.signal(number, self._handle)

    def _handle(self, number: int, frame: FrameType | None) -> None:
        if self.signal is None:
            self.signal = number
            return
        if self.on_second is not None:
            self.on_second(number)
        for child in multiprocessing.active_children():
            child.kill()
        os._exit(exit_status(number))

    @property
    def requested(self) -> bool:
        return self.signal is not None

    @property
    def exit_status(self) -> int:
        """The shell's status of a process ended by the signal received."""
        assert self.signal is not None
        return exit_status(self.signal)


def exit_status(number: int) -> int:
    return 128 + number


@contextmanager
def unsignalled_children() -> Iterator[None]:
    """Processes started inside never receive SIGINT or SIGTERM (they inherit both blocked).

    This process receives a signal sent meanwhile when the block ends.
    """
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
