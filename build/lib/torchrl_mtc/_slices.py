"""The ``[B, T]`` layout of history slices that the replay buffers write and the losses read.

A row holds consecutive steps of one trajectory, named by :data:`TRAJECTORY_KEY`; a short
slice is padded and :data:`MASK_KEY` marks its real steps. :func:`check_slice_rows` refuses a
row that crosses from one trajectory into another.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

TRAJECTORY_KEY: NestedKey = ("collector", "traj_ids")
MASK_KEY: NestedKey = ("collector", "mask")

SLICE_LAYOUTS = (
    "sample slices that stay in one trajectory: make_slice_replay_buffer, "
    "SliceSampler(output_layout='batch_time'), or SliceSampler(strict_length=True) or "
    "SliceSampler(strict_length=False, pad_output=True) viewed with as_slices"
)


def check_slice_rows(
    batch: TensorDictBase,
    *,
    traj_key: NestedKey = TRAJECTORY_KEY,
    mask_key: NestedKey = MASK_KEY,
    done_key: NestedKey | None = None,
) -> None:
    """Raises ``ValueError`` if a row of the ``[B, T]`` ``batch`` crosses a trajectory boundary.

    A row crosses one at step ``t > 0`` when step t is real (``mask_key`` is ``True`` there, or
    the batch has no mask) and ``traj_key`` differs from step t - 1, or ``done_key`` (when
    given) is set at step t - 1. Padded steps (``mask_key`` ``False``) may hold anything. A key
    absent from the batch is not checked: a batch without trajectory ids (and ``done_key``)
    passes unchecked, since nothing in it says where a trajectory ends.

    The check is a few elementwise operations on ``[B, T]`` and one read of a boolean (a
    device synchronisation on a GPU). It is skipped while ``torch.compile`` traces the caller or
    a CUDA graph captures it: compiled or replayed code does not run Python, so the check could
    not run on later batches anyway.
    """
    if batch.batch_dims != 2:
        raise ValueError(
            f"check_slice_rows takes a [B, T] batch of slices, got "
            f"batch_size={list(batch.batch_size)}."
        )
    rows, steps = batch.batch_size
    ids = batch.get(traj_key, None)
    done = None if done_key is None else batch.get(done_key, None)
    present = ids if ids is not None else done
    if present is None or _tracing(present):
        return
    crossing = None
    if ids is not None:
        if ids.numel() != batch.numel():
            raise ValueError(
                f"{traj_key!r} must hold one trajectory id per step; got shape "
                f"{list(ids.shape)} in a batch of {list(batch.batch_size)} steps."
            )
        ids = ids.reshape(rows, steps)
        crossing = ids[:, 1:] != ids[:, :-1]
    if done is not None:
        if done.shape != (rows, steps):
            done = done.reshape(rows, steps, -1).any(-1)
        done = done[:, :-1]
        crossing = done if crossing is None else crossing | done
    mask = batch.get(mask_key, None)
    if mask is not None:
        if mask.shape != (rows, steps):
            mask = mask.reshape(rows, steps, -1).all(-1)
        crossing = crossing & mask[:, 1:]
    if not crossing.any():
        return
    row, step = (int(i) for i in crossing.nonzero()[0])
    step += 1
    unmasked = "" if mask is not None else f" (the batch has no {mask_key!r})"
    if ids is not None and ids[row, step] != ids[row, step - 1]:
        found = (
            f"mixes two trajectories: {traj_key!r} goes from {int(ids[row, step - 1])} to "
            f"{int(ids[row, step])} at step {step}, a real step{unmasked}"
        )
    else:
        found = (
            f"goes on past the end of a slice or episode: {done_key!r} is set at step "
            f"{step - 1} and step {step} is real{unmasked}"
        )
    raise ValueError(f"row {row} of the {[rows, steps]} batch of slices {found}; {SLICE_LAYOUTS}.")


def _tracing(value: torch.Tensor) -> bool:
    """Whether ``torch.compile`` traces, or a CUDA graph captures, the operations on ``value``."""
    if torch.compiler.is_compiling():
        return True
    return value.is_cuda and torch.cuda.is_current_stream_capturing()
