"""Replay of history slices."""

from torchrl_mtc.data.replay import TRAJECTORY_KEY, as_slices, make_slice_replay_buffer

__all__ = ["TRAJECTORY_KEY", "as_slices", "make_slice_replay_buffer"]
