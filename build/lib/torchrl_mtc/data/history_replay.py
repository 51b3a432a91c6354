"""The replay buffer of an MTC run, for state or pixel observations."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict.utils import NestedKey, unravel_key

from torchrl_mtc.data.augmentation import RandomShiftTransform
from torchrl_mtc.data.pixel_replay import make_pixel_slice_replay_buffer
from torchrl_mtc.data.replay import (
    HistoryReplayBuffer,
    _history_slice_length,
    make_slice_replay_buffer,
)


def make_history_replay_buffer(
    capacity: int,
    history_length: int,
    num_slices: int,
    *,
    observation_key: NestedKey = "observation",
    trained_positions: int = 1,
    frame_stack: int | None = None,
    random_shift: int = 0,
    scratch_dir: str | Path | None = None,
    device: torch.device | str | None = None,
    pin_memory: bool = False,
    prefetch: int | None = None,
) -> HistoryReplayBuffer:
    """``[num_slices, L]`` slices of stored transitions, ``L = history_length +
    trained_positions - 1`` (``MTCLoss.slice_length``), for states or pixels.

    States: :func:`~torchrl_mtc.data.make_slice_replay_buffer`. With ``frame_stack`` (stacked
    RGB frames under ``observation_key``): :func:`~torchrl_mtc.data.make_pixel_slice_replay_buffer`,
    each frame stored once, and ``random_shift > 0`` shifts observation and next observation of
    every sampled slice by up to that many pixels. ``rb.batch_size`` is ``num_slices * L``; for
    ``B`` trained transitions per update take ``num_slices = B // trained_positions``.

    Args:
        capacity: number of transitions stored.
        history_length: H, the history of a trained step (``MTCLoss``'s ``history_length``).
        num_slices: slices per batch.

    Keyword Args:
        observation_key: the observation entry, stacked frames with ``frame_stack``. Defaults to
            ``"observation"``.
        trained_positions: K, the trained steps at the end of each slice (``MTCLoss``'s
            ``trained_positions``). Defaults to 1.
        frame_stack: frames per observation of a pixel observation; ``None`` for states.
        random_shift: the pixels a pixel slice is shifted by, at most. Defaults to 0.
        scratch_dir: if given, memory-mapped storage on disk there (for buffers larger than RAM).
        device: where sampled batches go.
        pin_memory: stage batches in page-locked memory, in the prefetch threads if any, for a
            non-blocking copy to a CUDA ``device``.
        prefetch: number of batches prepared in background threads.

    Examples:
        >>> rb = make_history_replay_buffer(1000, history_length=8, num_slices=32,
        ...                                 trained_positions=2)
        >>> rb.batch_size  # 32 slices of 8 + 2 - 1 steps; 32 * 2 trained transitions
        288
    """
    if frame_stack is None:
        if random_shift:
            raise ValueError(
                f"random_shift={random_shift} shifts images; observation {observation_key!r} "
                "is not a frame stack (pass frame_stack) or set random_shift=0."
            )
        return make_slice_replay_buffer(
            capacity,
            _history_slice_length(history_length, trained_positions),
            num_slices,
            scratch_dir=scratch_dir,
            device=device,
            pin_memory=pin_memory,
            prefetch=prefetch,
        )
    if random_shift < 0:
        raise ValueError(f"random_shift must be >= 0 pixels, got {random_shift!r}.")
    observations = [observation_key, unravel_key(("next", observation_key))]
    return make_pixel_slice_replay_buffer(
        capacity,
        history_length,
        num_slices,
        trained_positions=trained_positions,
        frame_stack=frame_stack,
        pixels_key=observation_key,
        scratch_dir=scratch_dir,
        augmentation=RandomShiftTransform(random_shift, observations) if random_shift else None,
        device=device,
        pin_memory=pin_memory,
        prefetch=prefetch,
    )
