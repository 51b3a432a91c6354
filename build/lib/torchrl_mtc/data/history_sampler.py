"""A slice sampler whose cost per sample does not grow with the number of stored transitions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_mtc._slices import MASK_KEY, TRAJECTORY_KEY
from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.data.safe_dump import load_state, save_state


class HistorySliceSampler(Sampler):
    """Samples ``[B, slice_len]`` trajectory slices, each ending at a uniformly drawn transition.

    **Distribution.** Each of the ``B = batch_size // slice_len`` slices *ends* at a stored
    transition drawn uniformly, with replacement, among all the transitions in the storage; the
    slice holds that transition and the up to ``slice_len - 1`` steps of its trajectory before it.
    Every stored transition is therefore the last step of a slice (the step ``MTCLoss`` trains)
    with probability ``1 / len(storage)``, whatever the length of its episode, and the first
    steps of an episode are trained with the shorter histories they have.

    **Layout.** The index is ``[B, slice_len]``, oldest step first. A slice with ``n < slice_len``
    steps (its trajectory has fewer steps before the drawn transition, or they were
    overwritten) is right-padded by repeating its last real step; ``("collector", "mask")`` is
    ``True`` on the ``n`` real steps. The batch's last dim is named ``"time"``.

    **Trajectories.** Two stored transitions are consecutive steps of a trajectory when they have
    the same ``traj_key`` and were written one after the other *for that trajectory*, with no
    ``done_key`` in between: the sampler keeps, per storage slot, the slot of the previous step
    of its trajectory, so trajectories may interleave in the storage in any order (several envs'
    batches flattened env-major, ``batch.reshape(-1)``) and a slice follows its own trajectory's
    steps. Trajectory ids must not be reused for another episode while the buffer lives (TorchRL
    collectors give each episode a new id).

    **Ring overwrite.** A slice is followed back to a step only while that step's slot still
    holds it: every slot keeps the write count at which it was written, and a step whose
    predecessor's slot was written later than itself has lost its predecessor. A slice never
    reads an overwritten step or a step of another trajectory; it is cut to the steps of its
    trajectory still stored.

    **Cost.** ``extend`` only records the written slots; the next ``sample`` reads their
    trajectory ids (and done flags) from the storage, ``O(new transitions)``, and then draws
    with ``O(slice_len)`` tensor operations on ``B`` or ``B * slice_len`` elements: the work
    does not grow with the number of stored transitions.

    Args:
        slice_len: the number of steps of a slice (``history_length``, or
            ``history_length + trained_positions - 1``).

    Keyword Args:
        traj_key: the trajectory id of each transition. Defaults to ``("collector", "traj_ids")``.
        done_key: the end-of-episode flag; ``None``, or absent from the storage, means
            trajectories are told apart by their ids alone. Defaults to ``("next", "done")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100),
        ...                             sampler=HistorySliceSampler(4), batch_size=2 * 4)
        >>> steps = TensorDict({"t": torch.arange(6),
        ...                     "collector": {"traj_ids": torch.tensor([0, 1, 0, 1, 0, 1])}}, [6])
        >>> _ = rb.extend(steps)
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> batch = rb.sample()
        >>> batch["t"], batch["collector", "mask"]
        (tensor([[0, 2, 2, 2],
                [1, 3, 3, 3]]), tensor([[ True,  True, False, False],
                [ True,  True, False, False]]))
    """

    def __init__(
        self,
        slice_len: int,
        *,
        traj_key: NestedKey = TRAJECTORY_KEY,
        done_key: NestedKey | None = ("next", "done"),
    ) -> None:
        check_positive_int("slice_len", slice_len)
        self.slice_len = slice_len
        self.traj_key = traj_key
        self.done_key = done_key
        self._empty()

    def _empty(self) -> None:
        # Per storage slot: the slot of the previous step of its trajectory (itself for none),
        # and the write count at which the slot was last written (-1 for never).
        self._previous = torch.empty(0, dtype=torch.long)
        self._written_at = torch.empty(0, dtype=torch.long)
        self._writes = 0
        # Per trajectory not known to be finished: (slot, write count) of its newest step.
        self._open: dict[int, tuple[int, int]] = {}
        # Slots written since the last sample, in write order, not yet linked.
        self._pending: list[torch.Tensor] = []

    def extend(self, index: torch.Tensor) -> None:
        index = torch.as_tensor(index)
        if index.ndim > 1:
            raise ValueError(
                "HistorySliceSampler needs a storage with ndim=1 (flat transitions); got write "
                f"indices of shape {list(index.shape)}."
            )
        self._pending.append(index.reshape(-1).to("cpu", torch.long))

    def add(self, index: int) -> None:
        self.extend(torch.tensor([index]))

    def sample(
        self, storage: Storage, batch_size: int
    ) -> tuple[torch.Tensor, dict[NestedKey, Any]]:
        if batch_size % self.slice_len:
            raise ValueError(
                f"batch_size={batch_size} is not a whole number of slices of "
                f"slice_len={self.slice_len}."
            )
        size = len(storage)
        if not size:
            raise RuntimeError("HistorySliceSampler cannot sample from an empty storage.")
        self._cover(storage)
        self._link_pending(storage)
        num_slices = batch_size // self.slice_len
        # chain[:, k]: k steps back along the stored links from a uniformly drawn end; a hop is
        # real while the slot it reaches was written before the one it leaves (a missing
        # predecessor links a slot to itself; an overwritten one was written later).
        chain = [torch.randint(size, (num_slices,), generator=self._rng)]
        for _ in range(1, self.slice_len):
            chain.append(self._previous[chain[-1]])
        chain = torch.stack(chain, dim=1)
        written_at = self._written_at[chain]
        real_hops = (written_at[:, 1:] < written_at[:, :-1]).cumprod(dim=1)
        length = 1 + real_hops.sum(dim=1, keepdim=True)
        time = torch.arange(self.slice_len)
        index = chain.gather(1, (length - 1 - time).clamp_min(0))
        return index, {MASK_KEY: time < length}

    def _set_sample_names(self, data: Any) -> Any:
        if is_tensor_collection(data) and data.batch_dims >= 2:
            data.names = [*([None] * (data.batch_dims - 1)), "time"]
        return data

    def _cover(self, storage: Storage) -> None:
        """Sizes the per-slot links to the storage's capacity (once, or after a smaller load)."""
        old, size = self._previous.numel(), storage.max_size
        if old < size:
            self._previous = torch.cat([self._previous, torch.arange(old, size)])
            self._written_at = torch.cat([self._written_at, torch.full((size - old,), -1)])

    def _link_pending(self, storage: Storage) -> None:
        """Links the slots written since the last sample to their trajectories' previous steps."""
        if not self._pending:
            return
        slots, written_at = self._last_writes(torch.cat(self._pending))
        self._pending = []
        trajectories, done = self._read(storage, slots)
        self._written_at[slots] = written_at

        order = torch.sort(trajectories, stable=True).indices
        grouped = trajectories[order]
        first = torch.ones_like(grouped, dtype=torch.bool)
        first[1:] = grouped[1:] != grouped[:-1]
        last = torch.ones_like(first)
        last[:-1] = first[1:]
        # The previous step of each new step: the trajectory's previous new step, else its
        # newest step from earlier extends; linked if that step is still stored and not done.
        previous = slots.clone()
        previous_at = torch.full_like(written_at, -1)
        previous_done = torch.zeros_like(done)
        inner = order[~first]
        before = order[torch.nonzero(~first).squeeze(-1) - 1]
        previous[inner] = slots[before]
        previous_at[inner] = written_at[before]
        previous_done[inner] = done[before]
        for position, trajectory in zip(
            order[first].tolist(), grouped[first].tolist(), strict=True
        ):
            tail = self._open.pop(trajectory, None)
            if tail is not None:
                previous[position], previous_at[position] = tail
        linked = (self._written_at[previous] == previous_at) & ~previous_done
        self._previous[slots] = torch.where(linked, previous, slots)

        newest = order[last]
        for trajectory, slot, at, finished in zip(
            grouped[last].tolist(),
            slots[newest].tolist(),
            written_at[newest].tolist(),
            done[newest].tolist(),
            strict=True,
        ):
            if not finished:
                self._open[trajectory] = (slot, at)
        self._forget_overwritten_tails()

    def _last_writes(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The written slots and their write counts, without the writes overwritten since.

        A slot written twice since the last sample holds its second write only (the ring
        wrapped); the first one is dropped, never linked.
        """
        count = slots.numel()
        written_at = torch.arange(self._writes, self._writes + count)
        self._writes += count
        distinct, inverse = torch.unique(slots, return_inverse=True)
        if distinct.numel() == count:
            return slots, written_at
        newest = torch.full_like(distinct, -1)
        newest.scatter_reduce_(0, inverse, torch.arange(count), "amax")
        newest = newest.sort().values  # back in write order
        return slots[newest], written_at[newest]

    def _forget_overwritten_tails(self) -> None:
        """Drops the unfinished trajectories whose newest step has been overwritten."""
        if not self._open:
            return
        tails = torch.tensor(list(self._open.values()))
        alive = (self._written_at[tails[:, 0]] == tails[:, 1]).tolist()
        if not all(alive):
            self._open = {
                trajectory: tail
                for (trajectory, tail), keep in zip(self._open.items(), alive, strict=True)
                if keep
            }

    def _read(self, storage: Storage, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The trajectory ids and done flags stored at ``slots``, ``[n]`` each."""
        stored = storage[:]
        if not is_tensor_collection(stored):
            raise TypeError(
                f"HistorySliceSampler reads {self.traj_key!r} from a tensordict storage "
                f"(LazyTensorStorage, LazyMemmapStorage); got {type(storage).__name__}."
            )
        trajectories = _column(stored, self.traj_key, slots)
        if trajectories is None:
            raise KeyError(
                f"the stored transitions have no trajectory ids {self.traj_key!r} (TorchRL "
                "collectors write ('collector', 'traj_ids'))."
            )
        done = None if self.done_key is None else _column(stored, self.done_key, slots)
        if done is None:
            done = torch.zeros(slots.numel(), dtype=torch.bool)
        return trajectories.long(), done.bool()

    def state_dict(self) -> dict[str, Any]:
        """The sampler's state; the per-slot links up to the last slot written only (the
        slots after it link to themselves, unwritten, as :meth:`_cover` makes them)."""
        open_trajectories = [(trajectory, *tail) for trajectory, tail in self._open.items()]
        written = torch.nonzero(self._written_at >= 0)
        filled = int(written[-1]) + 1 if written.numel() else 0
        return {
            "slice_len": self.slice_len,
            "writes": self._writes,
            "previous": self._previous[:filled].clone(),
            "written_at": self._written_at[:filled].clone(),
            "open": torch.tensor(open_trajectories, dtype=torch.long).reshape(-1, 3),
            "pending": torch.cat([torch.empty(0, dtype=torch.long), *self._pending]),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict["slice_len"] != self.slice_len:
            raise ValueError(
                f"the state is of a sampler with slice_len={state_dict['slice_len']!r}; this "
                f"one has slice_len={self.slice_len}."
            )
        self._writes = int(state_dict["writes"])
        self._previous = state_dict["previous"].to(torch.long).clone()
        self._written_at = state_dict["written_at"].to(torch.long).clone()
        self._open = {
            trajectory: (slot, at) for trajectory, slot, at in state_dict["open"].tolist()
        }
        pending = state_dict["pending"].to(torch.long).clone()
        self._pending = [pending] if pending.numel() else []

    def dumps(self, path: str | Path) -> None:
        save_state(path, self.state_dict())

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(load_state(path))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(slice_len={self.slice_len}, traj_key={self.traj_key!r}, "
            f"done_key={self.done_key!r})"
        )


def _column(stored: TensorDictBase, key: NestedKey, slots: torch.Tensor) -> torch.Tensor | None:
    """``stored[key]`` at ``slots`` as ``[n]`` (``None`` if absent), one value per transition."""
    column = stored.get(key, None)
    if column is None:
        return None
    if column[:1].numel() != 1:
        raise ValueError(
            f"{key!r} must hold one value per stored transition, got {list(column.shape[1:])} "
            "per transition: flatten [N, T] collector batches env-major (batch.reshape(-1)) "
            "before extending."
        )
    return column[slots.to(column.device)].reshape(-1).cpu()
