"""Small real networks and batches shared by the core tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_mtc.modules import MTCNetworks, make_mtc_networks
from torchrl_mtc.objectives import MTCLoss, make_loss

# Overrides that make a recipe run take seconds: tiny networks, short episodes, few frames.
TINY_RECIPE_OVERRIDES = [
    "network=tiny",
    "env.batch_size=16",
    "env.episode_length=100",
    "collector.init_random_frames=200",
    "eval.episodes=2",
    "logger.interval_frames=100",
]

OBS_DIM = 9
ACTION_DIM = 2
LATENT_DIM = 6


def action_spec() -> Bounded:
    return Bounded(-1.0, 1.0, shape=(ACTION_DIM,))


def small_networks(seed: int = 0, action_predictor: bool = True) -> MTCNetworks:
    torch.manual_seed(seed)
    return make_mtc_networks(
        OBS_DIM,
        action_spec(),
        latent_dim=LATENT_DIM,
        encoder_hidden=(32, 32),
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
        predictor_lstm_hidden=16,
        predictor_mlp_hidden=(16, 16),
        action_predictor=action_predictor,
    )


def small_loss(networks: MTCNetworks | None = None, **kwargs) -> MTCLoss:
    """The ``mtc`` preset's loss on ``networks`` (default :func:`small_networks`), H = 4."""
    networks = networks if networks is not None else small_networks()
    return make_loss("mtc", networks, **{"history_length": 4, **kwargs})


def slice_batch(batch: int = 16, steps: int = 4, seed: int = 0, terminated_fraction: float = 0.0) -> TensorDict:
    """A ``[batch, steps]`` batch of consecutive transitions (next observation = following one)."""
    generator = torch.Generator().manual_seed(seed)
    observations = torch.randn(batch, steps + 1, OBS_DIM, generator=generator)
    terminated = torch.rand(batch, steps, 1, generator=generator) < terminated_fraction
    return TensorDict(
        {
            "observation": observations[:, :-1],
            "action": torch.rand(batch, steps, ACTION_DIM, generator=generator) * 2 - 1,
            "next": {
                "observation": observations[:, 1:],
                "reward": torch.randn(batch, steps, 1, generator=generator),
                "done": terminated.clone(),
                "terminated": terminated,
            },
        },
        [batch, steps],
    )


def with_real_steps(batch: TensorDict, lengths: torch.Tensor) -> TensorDict:
    """``batch`` with the sampler's ``("collector", "mask")``: row b has ``lengths[b]`` real
    steps, then padding (a slice cut at an episode start)."""
    steps = batch.batch_size[-1]
    batch.set(("collector", "mask"), torch.arange(steps) < torch.as_tensor(lengths)[:, None])
    return batch
