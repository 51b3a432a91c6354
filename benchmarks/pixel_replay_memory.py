"""Bytes per stored transition of a frame-stacked pixel replay buffer: naive vs ``FramePool``.

Collects real cartpole_swingup pixel transitions (84x84 RGB, 3 stacked frames, action repeat
8, 125-step episodes), stores them in

* ``naive``: :func:`torchrl_mtc.data.make_slice_replay_buffer`, which stores ``pixels`` and
  ``("next", "pixels")`` as whole stacks;
* ``frame pool``: :func:`torchrl_mtc.data.pixel_replay.make_pixel_slice_replay_buffer`,
  which stores every frame once and rebuilds the stacks when sampling;

checks that both return the same sampled batch, and prints the bytes per transition (storage
and frame pool, as allocated, divided by the capacity) and what a paper-size buffer of
100k transitions costs.

    MUJOCO_GL=egl python benchmarks/pixel_replay_memory.py
    MUJOCO_GL=egl python benchmarks/pixel_replay_memory.py --transitions 500
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import TensorDictReplayBuffer  # noqa: E402

from torchrl_mtc.data import make_slice_replay_buffer  # noqa: E402
from torchrl_mtc.data.pixel_replay import FramePool, make_pixel_slice_replay_buffer  # noqa: E402
from torchrl_mtc.envs.pixels import make_dmc_pixel_env  # noqa: E402

PAPER_CAPACITY = 100_000
FRAME_STACK = 3


def row_bytes(buffer: TensorDictReplayBuffer) -> float:
    """Bytes per row of the buffer's transition storage."""
    return buffer.storage[:].bytes() / len(buffer)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transitions", type=int, default=250, help="transitions collected")
    args = parser.parse_args()

    capacity = args.transitions
    env = make_dmc_pixel_env("cartpole", "swingup", frame_stack=FRAME_STACK)
    collector = Collector(env, None, frames_per_batch=50, total_frames=capacity)
    naive = make_slice_replay_buffer(capacity, slice_length=3, num_slices=32)
    compact = make_pixel_slice_replay_buffer(capacity, 3, 32, pixels_key="pixels")
    for batch in collector:
        naive.extend(batch)
        compact.extend(batch)
    collector.shutdown()

    torch.manual_seed(0)
    expected = naive.sample()
    torch.manual_seed(0)
    if not (compact.sample() == expected).all():
        raise RuntimeError("the frame-pool buffer returned a different batch than the naive one")

    pool = next(t for t in compact.transform if isinstance(t, FramePool))
    frame_bytes = pool.nbytes / pool.capacity
    naive_bytes = row_bytes(naive)
    compact_bytes = row_bytes(compact) + pool.nbytes / capacity
    # The default pool for a paper-size buffer, see make_pixel_slice_replay_buffer.
    paper_frames = PAPER_CAPACITY + PAPER_CAPACITY // 8 + 2 * FRAME_STACK
    paper_bytes = row_bytes(compact) + frame_bytes * paper_frames / PAPER_CAPACITY

    print(
        f"{capacity} transitions, {pool.frames_written} frames written, sampled batches identical; "
        f"stored row {row_bytes(compact):.0f} bytes, frame {frame_bytes:,.0f} bytes"
    )
    print(f"{'buffer':<12} {'bytes/transition':>17} {'x naive':>8} {'100k transitions':>17}")
    print(
        f"{'naive':<12} {naive_bytes:>17,.0f} {1.0:>8.3f} {naive_bytes * PAPER_CAPACITY / 2**30:>14.2f} GiB"
    )
    print(
        f"{'frame pool':<12} {compact_bytes:>17,.0f} {compact_bytes / naive_bytes:>8.3f} "
        f"{paper_bytes * PAPER_CAPACITY / 2**30:>14.2f} GiB  ({paper_bytes:,.0f} bytes/transition)"
    )


if __name__ == "__main__":
    main()
