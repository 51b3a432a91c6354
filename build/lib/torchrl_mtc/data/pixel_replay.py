"""Replay of frame-stacked pixel slices that stores every rendered frame once.

A naive buffer of frame-stacked transitions holds ``pixels`` and ``("next", "pixels")``: 2 x 3
frames per step, although consecutive steps share all but one of them. :class:`FramePool`
is a replay-buffer transform that keeps each distinct frame once in a ring of frames and
replaces the two stacks of a stored transition by ``frame_stack + 1`` integer frame ids (the
observation's frames, oldest first, then the next observation's newest frame). At sample time
it gathers the frames back, so a ``[B, H]`` batch holds exactly what the naive buffer would have
returned, episode boundaries, padded slice ends and buffer wrap-around included.

Frames are shared only when they are bitwise equal to the ones they replace: a transition's
observation reuses the previous transition's next-observation frames when both belong to the
same trajectory, no episode ends in between and the stacks are identical. Otherwise (first
step of an episode, trajectories split across ``extend`` calls whose frames were evicted, ...)
its ``frame_stack`` observation frames are written anew, so the rebuild never depends on
how the env pads stacks at reset.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import torch
from tensordict import MemoryMappedTensor, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from torchrl_mtc._slices import TRAJECTORY_KEY
from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.data.replay import (
    HistoryReplayBuffer,
    _history_slice_length,
    batch_mover,
    make_slice_replay_buffer,
)


class FramePool(Transform):
    """Stores the frames of frame-stacked pixel observations once; rebuilds the stacks on sampling.

    On :meth:`~torchrl.data.ReplayBuffer.extend` (the inverse pass) it takes a flat ``[T]``
    batch of transitions with ``pixels_key`` and ``("next", pixels_key)`` of shape
    ``[frame_stack * C, H, W]`` (``CatFrames(dim=-3)`` stacks, newest frame last), writes
    their new frames into the pool and replaces both entries by ``ids_key``: int64
    ``[frame_stack + 1]`` frame ids. On sampling (the forward pass) it turns ``ids_key`` back
    into the two stacks, for any batch shape.

    Each new frame gets the next id of a counter and lives at ``id % capacity``; a sampled id
    whose slot holds another frame has been evicted and raises: ``capacity`` must cover the
    frames referenced by the transitions still stored (see :func:`make_pixel_slice_replay_buffer`).

    The frames, their ids and the counters are the module's extra state: ``state_dict()`` holds
    them and ``load_state_dict()`` restores them, so a replay dump carries the pool. Writing
    (``inv``) and reading (``forward``) hold a lock, so prefetch threads may sample while the
    buffer is extended.

    Args:
        capacity: number of frames the pool holds.
        frame_stack: frames per observation.

    Keyword Args:
        pixels_key: the stacked-frames entry. Defaults to ``"pixels"``.
        ids_key: the stored frame-id entry. Defaults to ``"frame_ids"``.
        traj_key: trajectory ids. Defaults to ``("collector", "traj_ids")``.
        done_key: end-of-episode flag. Defaults to ``("next", "done")``.
        scratch_dir: if given, the pool is a memory-mapped file in this directory.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> frames = torch.arange(6, dtype=torch.uint8).view(6, 1, 1, 1).expand(6, 3, 2, 2)
        >>> stacks = torch.stack([frames[[0, 0, 0]], frames[[0, 0, 1]], frames[[0, 1, 2]],
        ...                       frames[[1, 2, 3]]]).flatten(1, 2)
        >>> steps = TensorDict({"pixels": stacks[:3], "next": {"pixels": stacks[1:],
        ...     "done": torch.zeros(3, 1, dtype=torch.bool)},
        ...     "collector": {"traj_ids": torch.zeros(3, dtype=torch.long)}}, [3])
        >>> pool = FramePool(capacity=10, pixels_key="pixels")
        >>> stored = pool.inv(steps)
        >>> stored["frame_ids"]
        tensor([[0, 1, 2, 3],
                [1, 2, 3, 4],
                [2, 3, 4, 5]])
        >>> bool((pool(stored)["next", "pixels"] == steps["next", "pixels"]).all())
        True
    """

    def __init__(
        self,
        capacity: int,
        frame_stack: int = 3,
        *,
        pixels_key: NestedKey,
        ids_key: NestedKey = "frame_ids",
        traj_key: NestedKey = TRAJECTORY_KEY,
        done_key: NestedKey = ("next", "done"),
        scratch_dir: str | Path | None = None,
    ) -> None:
        check_positive_int("capacity", capacity)
        check_positive_int("frame_stack", frame_stack)
        super().__init__(in_keys=[], out_keys=[])
        self.capacity = capacity
        self.frame_stack = frame_stack
        self.pixels_key = pixels_key
        self.next_pixels_key = (
            "next",
            *((pixels_key,) if isinstance(pixels_key, str) else pixels_key),
        )
        self.ids_key = ids_key
        self.traj_key = traj_key
        self.done_key = done_key
        self.scratch_dir = None if scratch_dir is None else Path(scratch_dir)
        self._frames: torch.Tensor | None = None
        self._slot_ids = torch.full((capacity,), -1, dtype=torch.long)
        self._written = 0
        # Per unfinished trajectory: ids of its newest next-observation stack, which the
        # trajectory's next transition (in a later extend) is expected to observe.
        self._open: dict[int, torch.Tensor] = {}
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._lock = threading.Lock()

    def get_extra_state(self) -> dict[str, Any]:
        trajectories = list(self._open)
        heads = torch.empty(0, self.frame_stack, dtype=torch.long)
        if trajectories:
            heads = torch.stack([self._open[trajectory] for trajectory in trajectories])
        filled = min(self._written, self.capacity)  # frames live at id % capacity: a prefix
        return {
            "capacity": self.capacity,
            "frame_stack": self.frame_stack,
            "frames": None if self._frames is None else self._frames[:filled],
            "slot_ids": self._slot_ids[:filled],
            "frames_written": self._written,
            "open_trajectories": torch.tensor(trajectories, dtype=torch.long),
            "open_heads": heads,
        }

    def set_extra_state(self, state: dict[str, Any]) -> None:
        for name in ("capacity", "frame_stack"):
            if state[name] != getattr(self, name):
                raise ValueError(
                    f"the state is of a FramePool with {name}={state[name]!r}; this one has "
                    f"{name}={getattr(self, name)}."
                )
        frames = state["frames"]
        with self._lock:
            if frames is None:
                self._frames = None
            else:
                if (
                    self._frames is None
                    or self._frames.shape[1:] != frames.shape[1:]
                    or self._frames.dtype != frames.dtype
                ):
                    self._allocate(frames.shape[1:], frames.dtype)
                # a dump holds the filled slots (one of an earlier release, all of them)
                self._frames[: len(frames)].copy_(frames)
            slot_ids = state["slot_ids"]
            self._slot_ids.fill_(-1)
            self._slot_ids[: len(slot_ids)].copy_(slot_ids)
            self._written = int(state["frames_written"])
            self._open = dict(
                zip(state["open_trajectories"].tolist(), state["open_heads"].clone(), strict=True)
            )

    @property
    def frames_written(self) -> int:
        """Number of frames written so far (the id the next frame gets)."""
        return self._written

    @property
    def nbytes(self) -> int:
        """Bytes held by the pool (frames and their ids), 0 before the first write."""
        frames = 0 if self._frames is None else self._frames.numel() * self._frames.element_size()
        return frames + self._slot_ids.numel() * self._slot_ids.element_size()

    def _allocate(self, frame_shape: torch.Size, dtype: torch.dtype) -> None:
        shape = (self.capacity, *frame_shape)
        if self.scratch_dir is None:
            self._frames = torch.empty(shape, dtype=dtype)
        else:
            self.scratch_dir.mkdir(parents=True, exist_ok=True)
            self._frames = MemoryMappedTensor.empty(
                shape, dtype=dtype, filename=self.scratch_dir / "frames.memmap"
            )

    def _new_ids(self, count: int) -> torch.Tensor:
        ids = torch.arange(self._written, self._written + count)
        self._written += count
        return ids

    def _held(self, ids: torch.Tensor) -> bool:
        return bool((self._slot_ids[ids % self.capacity] == ids).all())

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        with self._lock:
            return self._store(tensordict)

    def _store(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims != 1:
            raise ValueError(
                f"FramePool stores flat [T] batches of consecutive transitions, got batch_size="
                f"{list(tensordict.batch_size)}; flatten multi-env batches env-major "
                "(data.reshape(-1))."
            )
        stack = self.frame_stack
        observation = tensordict.get(self.pixels_key)
        next_observation = tensordict.get(self.next_pixels_key)
        frames = observation.unflatten(-3, (stack, -1))
        next_frames = next_observation.unflatten(-3, (stack, -1))
        if not torch.equal(next_frames[:, :-1], frames[:, 1:]):
            raise ValueError(
                f"{self.next_pixels_key!r} is not {self.pixels_key!r} shifted by one frame: "
                "FramePool needs CatFrames(dim=-3) stacks with the newest frame last (image "
                "noise, if any, must be applied to single frames before stacking)."
            )
        if self._frames is None:
            self._allocate(frames.shape[2:], frames.dtype)
        steps = tensordict.shape[0]
        trajectory = tensordict.get(self.traj_key).reshape(steps)
        done = tensordict.get(self.done_key).reshape(steps)
        continues = torch.zeros(steps, dtype=torch.bool)
        continues[1:] = (
            (trajectory[1:] == trajectory[:-1])
            & ~done[:-1]
            & (observation[1:] == next_observation[:-1]).flatten(1).all(1)
        )
        starts = (~continues).nonzero().squeeze(-1).tolist()
        if steps + stack * len(starts) > self.capacity:
            raise ValueError(
                f"one extend of {steps} transitions may write {steps + stack * len(starts)} "
                f"frames, more than the pool holds ({self.capacity}); extend with smaller batches."
            )
        ids = torch.empty(steps, stack + 1, dtype=torch.long)
        new_ids, new_frames = [], []
        for begin, end in zip(starts, [*starts[1:], steps], strict=True):
            head = self._open.pop(int(trajectory[begin]), None)
            if (
                head is None
                or not self._held(head)
                or not torch.equal(self._frames[head % self.capacity], frames[begin])
            ):
                head = self._new_ids(stack)
                new_ids.append(head)
                new_frames.append(frames[begin])
            tail = self._new_ids(end - begin)
            new_ids.append(tail)
            new_frames.append(next_frames[begin:end, -1])
            sequence = torch.cat([head, tail])
            ids[begin:end] = sequence.unfold(0, stack + 1, 1)
            if not done[end - 1]:
                self._open[int(trajectory[end - 1])] = sequence[-stack:]
        written = torch.cat(new_ids)
        slots = written % self.capacity
        self._frames[slots] = torch.cat(new_frames)
        self._slot_ids[slots] = written
        oldest = self._written - self.capacity
        self._open = {key: value for key, value in self._open.items() if int(value[0]) >= oldest}
        stored = tensordict.exclude(self.pixels_key, self.next_pixels_key)
        stored.set(self.ids_key, ids)
        return stored

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        ids = tensordict.get(self.ids_key)
        with self._lock:
            if not self._held(ids):
                raise RuntimeError(
                    "sampled transitions refer to frames the pool has overwritten: its capacity "
                    f"({self.capacity}) is too small for the stored transitions; raise "
                    "frame_capacity."
                )
            frames = self._frames[ids % self.capacity]
        out = tensordict.exclude(self.ids_key)
        out.set(self.pixels_key, frames[..., :-1, :, :, :].flatten(-4, -3))
        out.set(self.next_pixels_key, frames[..., 1:, :, :, :].flatten(-4, -3))
        return out


def make_pixel_slice_replay_buffer(
    capacity: int,
    history_length: int,
    num_slices: int,
    *,
    trained_positions: int = 1,
    frame_stack: int = 3,
    frame_capacity: int | None = None,
    pixels_key: NestedKey,
    traj_key: NestedKey = TRAJECTORY_KEY,
    scratch_dir: str | Path | None = None,
    augmentation: Transform | None = None,
    device: torch.device | str | None = None,
    pin_memory: bool = False,
    prefetch: int | None = None,
) -> HistoryReplayBuffer:
    """The history slices of :func:`~torchrl_mtc.data.make_slice_replay_buffer` for frame stacks.

    Each frame is stored once (:class:`FramePool`: a transition costs one frame and
    ``frame_stack + 1`` ids, instead of ``2 * frame_stack`` frames). ``sample()`` returns
    ``[num_slices, L]`` slices, ``L = history_length + trained_positions - 1``, as a buffer of
    whole stacks would (``pixels``, ``("next", "pixels")`` uint8 ``[3 * frame_stack, 84, 84]``,
    ``("collector", "mask")``, ...), then ``augmentation``, then moved to ``device``. Extend it
    with flat collector batches (``data.reshape(-1)``); its dumps hold the pool's frames.

    Args:
        capacity: number of transitions stored.
        history_length: H, the history of a trained step.
        num_slices: slices per batch.
        trained_positions: K, the number of trained steps at the end of each slice.
        frame_stack: frames per observation.
        frame_capacity: frames the pool holds, at least those of the stored transitions, about
            ``capacity * (1 + frame_stack / episode_length)``, plus one collector batch with
            interleaved envs or prefetch. Defaults to ``capacity + capacity // 8 + 2 *
            frame_stack`` (episodes down to ~25 steps); reading an overwritten frame raises.
        pixels_key: the stacked-frames entry.
        traj_key: the trajectory id written by TorchRL collectors.
        scratch_dir: memory-mapped ``transitions/`` and ``frames/`` there, if given.
        augmentation: a transform applied to the rebuilt batches.
        device: where sampled batches go.
        pin_memory: stage batches in page-locked memory for a CUDA ``device``.
        prefetch: number of batches prepared in background threads.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_mtc.envs.pixels import make_dmc_pixel_env
        >>> collector = Collector(make_dmc_pixel_env("cartpole", "swingup"), None,
        ...                       frames_per_batch=10, total_frames=10)
        >>> rb = make_pixel_slice_replay_buffer(1000, 3, 4, pixels_key="pixels")
        >>> _ = rb.extend(next(iter(collector)))
        >>> batch = rb.sample()
        >>> batch["pixels"].shape, batch["next", "pixels"].dtype
        (torch.Size([4, 3, 9, 84, 84]), torch.uint8)
    """
    check_positive_int("capacity", capacity)
    check_positive_int("frame_stack", frame_stack)
    if frame_capacity is None:
        frame_capacity = capacity + capacity // 8 + 2 * frame_stack
    scratch = None if scratch_dir is None else Path(scratch_dir)
    rb = make_slice_replay_buffer(
        capacity,
        _history_slice_length(history_length, trained_positions),
        num_slices,
        traj_key=traj_key,
        scratch_dir=None if scratch is None else scratch / "transitions",
        prefetch=prefetch,
    )
    rb.append_transform(
        FramePool(
            frame_capacity,
            frame_stack,
            pixels_key=pixels_key,
            traj_key=traj_key,
            scratch_dir=None if scratch is None else scratch / "frames",
        )
    )
    for transform in (augmentation, batch_mover(device, pin_memory)):
        if transform is not None:
            rb.append_transform(transform)
    return rb
