"""Replay of history slices for ``MTCLoss``.

Every transition of an episode is trained, including its first H-1 steps, whose history is
shorter than H. The sampler picks slices of H steps with ``span=(True, False)``: a slice may
start before its episode's first step and is then cut to the steps that exist, so the last
step of a slice (the transition it trains) is equally likely to be any step of the episode.
The ``[B, H]`` layout pads a short slice on the right by repeating its last real step and
writes ``("collector", "mask")``; ``MTCLoss`` trains the last *real* step of each row and
reads the LSTM output there, so the padding never enters a history.

``SliceSampler`` draws trajectories uniformly and then a position within: uniform over
transitions when episodes have equal length (DMC: 1000 steps, Meta-World: 500); an episode
still being collected is drawn as often as a finished one.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from torchrl_mtc.modules._layers import check_positive_int

TRAJECTORY_KEY: NestedKey = ("collector", "traj_ids")


def make_slice_replay_buffer(
    capacity: int,
    history_length: int,
    num_slices: int,
    *,
    traj_key: NestedKey = TRAJECTORY_KEY,
    scratch_dir: str | Path | None = None,
    device: torch.device | str | None = None,
    prefetch: int | None = None,
) -> TensorDictReplayBuffer:
    """A replay buffer whose ``sample()`` returns ``[num_slices, history_length]`` slices.

    Args:
        capacity: number of transitions stored.
        history_length: H, the slice length.
        num_slices: B, slices per batch (the paper's batch size).
        traj_key: the trajectory id written by TorchRL collectors; slices never cross it.
        scratch_dir: if given, memory-mapped storage on disk there (for buffers larger than RAM).
        device: where sampled batches go.
        prefetch: number of batches prepared in the background.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_slice_replay_buffer(1000, history_length=4, num_slices=8)
        >>> steps = TensorDict({"step": torch.arange(20), "collector": {"traj_ids": torch.zeros(20, dtype=torch.long)}}, [20])
        >>> _ = rb.extend(steps)
        >>> rb.sample().shape
        torch.Size([8, 4])
    """
    check_positive_int("capacity", capacity)
    check_positive_int("history_length", history_length)
    check_positive_int("num_slices", num_slices)
    if history_length > capacity:
        raise ValueError(f"history_length={history_length} cannot exceed the buffer capacity={capacity}.")
    if scratch_dir is not None:
        storage = LazyMemmapStorage(capacity, scratch_dir=str(scratch_dir), device="cpu")
    else:
        storage = LazyTensorStorage(capacity, device="cpu")
    sampler = SliceSampler(
        slice_len=history_length,
        traj_key=traj_key,
        span=(True, False),
        strict_length=False,
        output_layout="batch_time",
        cache_values=False,
    )
    return TensorDictReplayBuffer(
        storage=storage,
        sampler=sampler,
        batch_size=num_slices * history_length,
        prefetch=prefetch,
        transform=None if device is None else (lambda batch: batch.to(device)),
    )


def as_slices(batch: TensorDictBase, history_length: int) -> TensorDictBase:
    """Views a flat ``[B * H]`` batch of consecutive H-step slices as ``[B, H]``.

    For samplers that return flat, full-length slices (e.g. ``SliceSampler(strict_length=True)``).
    """
    check_positive_int("history_length", history_length)
    if batch.batch_dims != 1:
        raise ValueError(f"as_slices expects a flat [B * H] batch, got batch_size={list(batch.batch_size)}.")
    size = batch.batch_size[0]
    if size % history_length:
        raise ValueError(
            f"a flat batch of {size} items is not a whole number of slices of history_length={history_length} "
            "(a sampler with strict_length=False returns short slices: use make_slice_replay_buffer instead)."
        )
    return batch.reshape(size // history_length, history_length)
