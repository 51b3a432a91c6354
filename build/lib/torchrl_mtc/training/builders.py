"""Builders of the training pieces, from plain arguments (the recipes translate configs)."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType


def make_collector(
    env: EnvBase,
    policy: torch.nn.Module,
    *,
    total_frames: int,
    frames_per_batch: int,
    init_random_frames: int,
    policy_device: torch.device | str = "cpu",
) -> Collector:
    """A single-process TorchRL collector; the first ``init_random_frames`` use random actions."""
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        policy_device=policy_device,
        env_device="cpu",
        storing_device="cpu",
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
    )


def make_optimizers(
    groups: Mapping[str, list[torch.nn.Parameter]],
    lr: float,
    alpha_lr: float | None = None,
    *,
    capturable: bool = False,
    fused: bool = True,
) -> dict[str, torch.optim.Adam]:
    """One Adam per loss key over the parameters that key trains (``loss_parameter_groups``).

    ``alpha_lr`` is the learning rate of the total-correlation multiplier (``loss_tc_alpha``);
    ``capturable`` keeps Adam's step on the device, for CUDA graphs. ``fused`` steps each
    optimizer in one kernel over all its tensors (CPU and CUDA) instead of about ten operations
    per tensor: the same update to float rounding, and on a CPU the single largest overhead of
    an eager MTC update (five optimizers over some forty tensors).
    """
    optimizers = {}
    for key, params in groups.items():
        if params:
            rate = alpha_lr if key == "loss_tc_alpha" and alpha_lr is not None else lr
            optimizers[key] = torch.optim.Adam(params, lr=rate, capturable=capturable, fused=fused)
    return optimizers
