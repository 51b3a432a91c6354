"""Replay of history slices, for state and pixel observations, and image augmentation."""

from torchrl_mtc._slices import TRAJECTORY_KEY, check_slice_rows
from torchrl_mtc.data.augmentation import RandomShift, RandomShiftTransform, shift_images
from torchrl_mtc.data.history_replay import make_history_replay_buffer
from torchrl_mtc.data.history_sampler import HistorySliceSampler
from torchrl_mtc.data.pixel_replay import FramePool, make_pixel_slice_replay_buffer
from torchrl_mtc.data.replay import HistoryReplayBuffer, as_slices, make_slice_replay_buffer
from torchrl_mtc.data.safe_dump import DumpFormatError
from torchrl_mtc.data.unread_entries import unread_policy_entries

__all__ = [
    "TRAJECTORY_KEY",
    "DumpFormatError",
    "FramePool",
    "HistoryReplayBuffer",
    "HistorySliceSampler",
    "RandomShift",
    "RandomShiftTransform",
    "as_slices",
    "check_slice_rows",
    "make_history_replay_buffer",
    "make_pixel_slice_replay_buffer",
    "make_slice_replay_buffer",
    "shift_images",
    "unread_policy_entries",
]
