"""Replay of history slices for ``MTCLoss``.

Every transition of an episode is trained, including its first H-1 steps, whose history is
shorter than H. :class:`~torchrl_mtc.data.history_sampler.HistorySliceSampler` draws the last
step of each slice (the transition it trains) uniformly among the stored transitions and takes
up to ``slice_len - 1`` steps of its trajectory before it, so every stored transition is
trained equally often, whatever the length of its episode. The ``[B, L]`` layout pads a short
slice on the right by repeating its last real step and writes ``("collector", "mask")``;
``MTCLoss`` trains the last *real* step of each row and reads the LSTM output there, so the
padding never enters a history. See ``docs/replay.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import ExcludeTransform

from torchrl_mtc._slices import MASK_KEY, SLICE_LAYOUTS, TRAJECTORY_KEY, check_slice_rows
from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.data.history_sampler import HistorySliceSampler
from torchrl_mtc.data.safe_dump import DumpFormatError, load_state, save_state


class HistoryReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` whose dumps are read without unpickling.

    :meth:`dumps` writes the storage's transitions, the writer's, sampler's and transforms'
    state (a :class:`~torchrl_mtc.data.FramePool`'s frames and counters included) and the
    buffer's generator as raw tensor files and JSON (:mod:`torchrl_mtc.data.safe_dump`);
    :meth:`loads` checks the dump's format and that it fits this buffer before replacing the
    buffer's content. TorchRL's own ``dumps`` writes a pickle (``prefetch.pkl``) and reads memmap
    tensordicts with ``allow_pickle=True``: a run folder from someone else could run code.

    Batches already prefetched are not part of a dump: after :meth:`loads` the queue starts
    empty and the next batches are drawn from the loaded state. Entries the buffer leaves out
    when writing (an ``ExcludeTransform(..., inverse=True)`` among its transforms, see
    :func:`~torchrl_mtc.data.unread_policy_entries`) are left out of a dump it loads too, so an
    older dump that holds them resumes as lean as a new one.

    Takes the arguments of :class:`~torchrl.data.TensorDictReplayBuffer`; the storage must be a
    tensordict storage (:class:`~torchrl.data.LazyTensorStorage`,
    :class:`~torchrl.data.LazyMemmapStorage`).
    """

    def dumps(self, path: str | Path) -> None:
        """Writes the buffer to the folder ``path`` (created if needed)."""
        self.synchronize()
        with self._replay_lock:
            state = {
                "buffer": self._description(),
                "storage": _storage_state(self.storage),
                "writer": self.writer.state_dict(),
                "sampler": self.sampler.state_dict(),
                "transform": dict(self.transform.state_dict()),
                "rng": None if self._rng is None else self._rng.get_state(),
            }
            save_state(path, state)

    def loads(self, path: str | Path) -> None:
        """Replaces the buffer's content by the dump in the folder ``path``.

        Raises:
            DumpFormatError: ``path`` is not a dump of this format and version.
            ValueError: the dump is of a buffer with another capacity, sampler or transforms.
        """
        state = load_state(path)
        self._check_fits(state, path)
        transitions = _stored_transitions(state["storage"], path)
        if transitions is not None:
            transitions = transitions.exclude(*self._excluded_on_write())
        self.synchronize()
        with self._futures_lock:
            self._clear_prefetch_queue_locked()
            with self._replay_lock:
                self.empty()
                if transitions is not None:
                    self.storage.set(torch.arange(len(transitions)), transitions)
                self.writer.load_state_dict(state["writer"])
                self.sampler.load_state_dict(state["sampler"])
                self.transform.load_state_dict(state["transform"])
                if state["rng"] is not None:
                    generator = torch.Generator()
                    generator.set_state(state["rng"])
                    self.set_rng(generator)

    def _excluded_on_write(self) -> list[NestedKey]:
        return [
            key
            for transform in self.transform
            if isinstance(transform, ExcludeTransform) and transform.inverse
            for key in transform.excluded_keys
        ]

    def _description(self) -> dict[str, Any]:
        return {
            "capacity": self.storage.max_size,
            "sampler": type(self.sampler).__name__,
            "transform": sorted(self.transform.state_dict()),
        }

    def _check_fits(self, state: dict[str, Any], path: str | Path) -> None:
        missing = {"buffer", "storage", "writer", "sampler", "transform", "rng"} - set(state)
        if missing:
            raise DumpFormatError(
                f"{path} is not a replay buffer dump: it has no {sorted(missing)}."
            )
        saved, own = state["buffer"], self._description()
        for field, value in own.items():
            if saved.get(field) != value:
                raise ValueError(
                    f"{path} holds a buffer with {field}={saved.get(field)!r}; this buffer has "
                    f"{field}={value!r}."
                )


def _storage_state(storage: Storage) -> dict[str, Any]:
    """The stored transitions, ``{"length": n, "entries": [{"key": [...], "value": tensor}]}``."""
    length = len(storage)
    entries = []
    if length:
        for key, value in storage[:].items(include_nested=True, leaves_only=True):
            if not isinstance(value, torch.Tensor):
                raise TypeError(
                    f"cannot dump the stored entry {key!r}: a {type(value).__name__} is not a "
                    "tensor."
                )
            entries.append({"key": list(key) if isinstance(key, tuple) else [key], "value": value})
    return {"length": length, "entries": entries}


def _stored_transitions(state: dict[str, Any], path: str | Path) -> TensorDict | None:
    """The ``[n]`` transitions of :func:`_storage_state` (``None`` for an empty storage)."""
    length = state["length"]
    if not length:
        return None
    transitions = TensorDict(batch_size=[length])
    for entry in state["entries"]:
        if entry["value"].shape[:1] != (length,):
            raise DumpFormatError(
                f"{path}: the stored entry {entry['key']} has shape {list(entry['value'].shape)}, "
                f"not [{length}, ...]."
            )
        transitions.set(tuple(entry["key"]), entry["value"])
    return transitions


class _ToDevice:
    """Moves sampled batches to ``device``, through page-locked memory if ``pin_memory``."""

    def __init__(self, device: torch.device, pin_memory: bool) -> None:
        self.device = device
        self.pin_memory = pin_memory

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        if self.pin_memory:
            return batch.pin_memory().to(self.device, non_blocking=True)
        return batch.to(self.device)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(device={self.device}, pin_memory={self.pin_memory})"


def batch_mover(device: torch.device | str | None, pin_memory: bool = False) -> _ToDevice | None:
    """The replay-buffer transform that sends sampled batches to ``device`` (``None``: none).

    ``pin_memory=True`` copies each batch to page-locked memory first, then to the CUDA
    ``device`` without blocking (in the prefetch threads when the buffer prefetches).
    """
    if device is None:
        if pin_memory:
            raise ValueError("pin_memory=True stages batches for a CUDA device; got device=None.")
        return None
    device = torch.device(device)
    if pin_memory and device.type != "cuda":
        raise ValueError(
            f"pin_memory=True stages batches for a CUDA device; got device={str(device)!r}."
        )
    return _ToDevice(device, pin_memory)


def _history_slice_length(history_length: int, trained_positions: int = 1) -> int:
    """L = ``history_length + trained_positions - 1``, the steps of the slices ``MTCLoss`` takes.

    The slice length of ``MTCLoss(history_length=H, trained_positions=K)`` (its
    ``slice_length``), both arguments checked.
    """
    check_positive_int("history_length", history_length)
    check_positive_int("trained_positions", trained_positions)
    return history_length + trained_positions - 1


def make_slice_replay_buffer(
    capacity: int,
    slice_length: int,
    num_slices: int,
    *,
    traj_key: NestedKey = TRAJECTORY_KEY,
    scratch_dir: str | Path | None = None,
    device: torch.device | str | None = None,
    pin_memory: bool = False,
    prefetch: int | None = None,
) -> HistoryReplayBuffer:
    """A replay buffer whose ``sample()`` returns ``[num_slices, slice_length]`` history slices.

    For ``MTCLoss`` pass ``slice_length=loss.slice_length``, ``history_length +
    trained_positions - 1``: the loss trains the last ``trained_positions`` real steps of each
    slice. Slices are drawn by :class:`~torchrl_mtc.data.history_sampler.HistorySliceSampler`:
    their last step is uniform over the stored transitions.

    ``rb.batch_size`` is ``num_slices * slice_length``: TorchRL counts the steps a sample reads,
    which ``sample()`` returns as ``[num_slices, slice_length]`` (``rb.sample(n)`` takes ``n //
    slice_length`` slices; ``n`` must be a multiple of ``slice_length``). It is not the number
    of transitions an update trains: ``MTCLoss`` trains the last ``trained_positions`` real steps
    of each slice, ``num_slices * trained_positions`` transitions per batch (a slice cut at an
    episode start to fewer real steps trains those), so for ``B`` trained transitions per update
    take ``num_slices = B // trained_positions``.

    Args:
        capacity: number of transitions stored.
        slice_length: L, the steps of a slice.
        num_slices: slices per batch (with ``trained_positions=1``, the paper's batch size).

    Keyword Args:
        traj_key: the trajectory id written by TorchRL collectors; slices follow it.
        scratch_dir: if given, memory-mapped storage on disk there (for buffers larger than RAM).
        device: where sampled batches go.
        pin_memory: stage batches in page-locked memory for a non-blocking copy to a CUDA
            ``device``.
        prefetch: number of batches prepared in background threads.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_slice_replay_buffer(1000, slice_length=4, num_slices=8)
        >>> steps = TensorDict({"step": torch.arange(20),
        ...                     "collector": {"traj_ids": torch.zeros(20, dtype=torch.long)}}, [20])
        >>> _ = rb.extend(steps)
        >>> rb.sample().shape, rb.batch_size
        (torch.Size([8, 4]), 32)
    """
    check_positive_int("capacity", capacity)
    check_positive_int("slice_length", slice_length)
    check_positive_int("num_slices", num_slices)
    if slice_length > capacity:
        raise ValueError(
            f"slices of slice_length={slice_length} steps cannot exceed the buffer "
            f"capacity={capacity}."
        )
    if prefetch is not None and (
        not isinstance(prefetch, int) or isinstance(prefetch, bool) or prefetch < 0
    ):
        raise ValueError(f"prefetch must be a number of batches >= 0, got {prefetch!r}.")
    if scratch_dir is not None:
        storage = LazyMemmapStorage(capacity, scratch_dir=str(scratch_dir), device="cpu")
    else:
        storage = LazyTensorStorage(capacity, device="cpu")
    return HistoryReplayBuffer(
        storage=storage,
        sampler=HistorySliceSampler(slice_length, traj_key=traj_key),
        batch_size=num_slices * slice_length,
        prefetch=prefetch,
        transform=batch_mover(device, pin_memory),
    )


def as_slices(
    batch: TensorDictBase,
    slice_length: int,
    *,
    traj_key: NestedKey = TRAJECTORY_KEY,
    mask_key: NestedKey = MASK_KEY,
    done_key: NestedKey | None = ("next", "done"),
) -> TensorDictBase:
    """Views a flat ``[B * L]`` batch of consecutive L-step slices as ``[B, L]``, checked.

    ``slice_length`` is L, the steps of a slice (``loss.slice_length`` for ``MTCLoss``). For
    TorchRL's ``SliceSampler(slice_len=L)`` with ``strict_length=True`` (full slices only) or
    with ``strict_length=False, pad_output=True`` (short slices padded to L, with
    ``("collector", "mask")``). A ``SliceSampler(strict_length=False)`` without padding returns
    slices of different lengths back to back: a row of the view would join the end of one slice
    to the start of the next, a history that never happened. Such a batch is refused by
    :func:`check_slice_rows` (a row whose ``traj_key`` changes, or that goes on after a
    ``done_key``, at a real step), even when its size happens to be a multiple of L.

    Keyword Args:
        traj_key: the trajectory id of each step. Defaults to ``("collector", "traj_ids")``.
        mask_key: the sampler's mask of real steps. Defaults to ``("collector", "mask")``.
        done_key: the end of a slice or episode. In its flat layout ``SliceSampler`` sets
            ``("next", "done")`` at the last step of every slice, so this also catches two
            slices of one trajectory in a row. ``None`` checks trajectory ids only. Defaults to
            ``("next", "done")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ids = torch.tensor([0, 0, 0, 1, 1, 1])
        >>> as_slices(TensorDict({"collector": {"traj_ids": ids}}, [6]), 3).shape
        torch.Size([2, 3])
        >>> as_slices(TensorDict({"collector": {"traj_ids": ids}}, [6]), 2)
        Traceback (most recent call last):
        ...
        ValueError: row 1 of the [3, 2] batch of slices mixes two trajectories: ...
    """
    check_positive_int("slice_length", slice_length)
    if batch.batch_dims != 1:
        raise ValueError(
            f"as_slices expects a flat [B * L] batch, got batch_size={list(batch.batch_size)}."
        )
    size = batch.batch_size[0]
    if size % slice_length:
        raise ValueError(
            f"a flat batch of {size} items is not a whole number of slices of "
            f"slice_length={slice_length} (a SliceSampler with strict_length=False and no "
            f"padding returns short slices); {SLICE_LAYOUTS}."
        )
    slices = batch.reshape(size // slice_length, slice_length)
    check_slice_rows(slices, traj_key=traj_key, mask_key=mask_key, done_key=done_key)
    return slices
