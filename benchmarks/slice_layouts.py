"""Which stored steps ``MTCLoss`` trains with TorchRL's ``SliceSampler``, layout by layout,
against the project's ``HistorySliceSampler`` (``make_slice_replay_buffer``).

Collects ``--frames`` transitions of gymnasium's ``InvertedPendulum-v5`` with a random policy
(its episodes end when the pole falls: a few steps to a few dozen), stores them in a TorchRL
buffer, and samples ``--batches`` batches of ``--slices`` slices of T = ``loss.slice_length``
steps (``MTCLoss`` defaults: history_length 8, one trained step, the last real one of a row).
For each layout it prints:

* ``support``: the fraction of stored steps that some slice of the sampler trains (from the
  episode lengths: a full slice of T steps must end there, or, padded, a whole shorter episode);
* ``trained``: the fraction of stored steps trained at least once in the sampled batches;
* ``terminal``: the fraction of trained rows whose step is an episode's last one, against the
  fraction of stored steps that are.

Then, for ``--ragged-batches`` batches of ``SliceSampler(strict_length=False)`` without
padding (flat, of varying size), how many ``as_slices`` viewed as ``[B, T]`` before it checked
rows (their size divides by T), how many of those have a row that mixes two episodes, and how
many ``as_slices`` accepts now. Each layout's batch is also fed to ``MTCLoss`` once.

    MUJOCO_GL=egl python benchmarks/slice_layouts.py
    MUJOCO_GL=egl python benchmarks/slice_layouts.py --frames 5000 --batches 100
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv

from torchrl_mtc import MTCLoss, as_slices, make_mtc_networks, make_slice_replay_buffer
from torchrl_mtc.data import TRAJECTORY_KEY

MASK_KEY = ("collector", "mask")


def collect(frames: int, seed: int) -> tuple[TensorDict, TransformedEnv]:
    env = TransformedEnv(GymEnv("InvertedPendulum-v5"), DoubleToFloat())
    env.set_seed(seed)
    collector = Collector(env, None, frames_per_batch=1000, total_frames=frames)
    data = torch.cat([batch.reshape(-1) for batch in collector])
    collector.shutdown()
    return data, env


def episode_positions(data: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """Each stored step's position in its episode and the episode's stored length."""
    ids = data[TRAJECTORY_KEY]
    start = torch.ones_like(ids, dtype=torch.bool)
    start[1:] = ids[1:] != ids[:-1]
    episode = start.cumsum(0) - 1
    lengths = torch.bincount(episode)
    first = torch.nonzero(start).squeeze(-1)
    return torch.arange(len(ids)) - first[episode], lengths[episode]


def torchrl_buffer(
    data: TensorDict, slice_len: int, slices: int, **kwargs
) -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(data)),
        sampler=SliceSampler(slice_len=slice_len, traj_key=TRAJECTORY_KEY, **kwargs),
        batch_size=slices * slice_len,
    )
    buffer.extend(data)
    return buffer


def trained_index(batch: TensorDictBase) -> torch.Tensor:
    """The storage slot of the step each ``[B, T]`` row trains: its last real step."""
    rows, steps = batch.batch_size
    mask = batch.get(MASK_KEY, None)
    last = torch.full((rows,), steps - 1) if mask is None else mask.reshape(rows, steps).sum(-1) - 1
    return batch["index"].reshape(rows, steps)[torch.arange(rows), last]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--batches", type=int, default=400)
    parser.add_argument("--slices", type=int, default=256)
    parser.add_argument("--ragged-batches", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    warnings.filterwarnings("ignore", "SliceSampler returned a short flat batch")
    warnings.filterwarnings("ignore", "No target network updater")

    data, env = collect(args.frames, args.seed)
    networks = make_mtc_networks(env.observation_spec["observation"].shape[-1], env.action_spec)
    loss = MTCLoss(
        networks.encoder,
        networks.policy,
        networks.qvalue,
        networks.dynamics_predictor,
        networks.action_predictor,
    )
    T = loss.slice_length
    position, length = episode_positions(data)
    terminal = data["next", "done"].reshape(-1)
    stored = len(data)
    print(
        f"InvertedPendulum-v5, random policy: {stored} steps in {int((position == 0).sum())} "
        f"episodes (mean {stored / int((position == 0).sum()):.1f} steps, {int(length.min())} to "
        f"{int(length.max())}), {terminal.float().mean():.1%} of stored steps terminal; T = {T}, "
        f"{args.batches} batches of {args.slices} slices per layout"
    )

    full_slice_end = position >= T - 1
    layouts: dict[str, tuple[Callable[[], TensorDictBase], torch.Tensor]] = {}
    strict = torchrl_buffer(data, T, args.slices, strict_length=True)
    layouts["SliceSampler(strict_length=True) + as_slices"] = (
        lambda: as_slices(strict.sample(), T),
        full_slice_end,
    )
    padded = torchrl_buffer(data, T, args.slices, strict_length=False, pad_output=True)
    padded_support = full_slice_end | ((length < T) & (position == length - 1))
    layouts["SliceSampler(strict_length=False, pad_output=True) + as_slices"] = (
        lambda: as_slices(padded.sample(), T),
        padded_support,
    )
    batch_time = torchrl_buffer(
        data, T, args.slices, strict_length=False, output_layout="batch_time"
    )
    layouts["SliceSampler(strict_length=False, output_layout='batch_time')"] = (
        batch_time.sample,
        padded_support,
    )
    history = make_slice_replay_buffer(stored, T, args.slices)
    history.extend(data)
    layouts["HistorySliceSampler (make_slice_replay_buffer)"] = (
        history.sample,
        torch.ones(stored, dtype=torch.bool),
    )

    print(f"\n{'layout':<66} {'support':>8} {'trained':>8} {'terminal':>9}")
    for name, (sample, support) in layouts.items():
        out = loss(sample())
        assert torch.isfinite(out["loss_qvalue"]), name
        slots = torch.cat([trained_index(sample()) for _ in range(args.batches)])
        trained = torch.zeros(stored, dtype=torch.bool)
        trained[slots] = True
        assert not (trained & ~support).any(), f"{name}: a trained step outside the support"
        print(
            f"{name:<66} {support.float().mean():>8.1%} {trained.float().mean():>8.1%} "
            f"{terminal[slots].float().mean():>9.1%}"
        )
    print(f"{'(stored steps)':<66} {'':>8} {'':>8} {terminal.float().mean():>9.1%}")

    ragged = torchrl_buffer(data, T, args.slices, strict_length=False)
    viewed = mixed = accepted = 0
    for _ in range(args.ragged_batches):
        flat = ragged.sample()
        if len(flat) % T:
            continue
        viewed += 1
        ids = flat[TRAJECTORY_KEY].reshape(-1, T)
        mixed += bool((ids[:, 1:] != ids[:, :-1]).any())
        try:
            as_slices(flat, T)
        except ValueError:
            continue
        accepted += 1
    print(
        f"\nSliceSampler(strict_length=False), flat, no padding: {args.ragged_batches} batches, "
        f"{viewed} of a size that divides by T (viewed as [B, T] before rows were checked), "
        f"{mixed} of those with a row that mixes two episodes; accepted now: {accepted}"
    )


if __name__ == "__main__":
    main()
