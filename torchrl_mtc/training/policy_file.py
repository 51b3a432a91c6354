"""A self-contained policy file: the trained actor and what is needed to rebuild it.

It holds plain tensors, numbers and strings only and loads with ``weights_only=True``, so a
policy received from someone else cannot run code. The evaluation recipe needs nothing else:
no training config, no checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.modules import MTCNetworks, make_actor, make_policy
from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.training.checkpoint import atomic_torch_save, safe_load

POLICY_FORMAT = "torchrl-mtc-policy"
POLICY_VERSION = 1


def save_policy(
    path: str | Path,
    networks: MTCNetworks,
    *,
    observation_dim: int,
    encoder_hidden: Sequence[int],
    actor_hidden: Sequence[int],
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Writes the actor (encoder + policy) of ``networks`` with its sizes and action bounds."""
    action_spec = networks.policy.spec[networks.policy.dist_sample_keys[0]]
    payload = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "observation_key": networks.encoder.in_keys[0],
        "observation_dim": int(observation_dim),
        "latent_dim": int(networks.encoder.latent_dim),
        "encoder_hidden": [int(h) for h in encoder_hidden],
        "actor_hidden": [int(h) for h in actor_hidden],
        "action_low": action_spec.space.low.detach().cpu().clone(),
        "action_high": action_spec.space.high.detach().cpu().clone(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in networks.actor.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    path = Path(path)
    atomic_torch_save(payload, path)
    return path


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[ProbabilisticActor, dict[str, Any]]:
    """Rebuilds the actor saved by :func:`save_policy`; returns ``(actor, payload)``.

    Raises:
        ValueError: when the file is not a torchrl-mtc policy file.
    """
    payload = safe_load(path)
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{path} is not a torchrl-mtc policy file (format {POLICY_FORMAT!r}).")
    if payload["version"] != POLICY_VERSION:
        raise ValueError(f"{path} has policy format version {payload['version']}, this library reads {POLICY_VERSION}.")
    low, high = payload["action_low"], payload["action_high"]
    spec = Bounded(low, high, shape=low.shape)
    encoder = GaussianEncoder(
        payload["observation_dim"],
        payload["latent_dim"],
        payload["encoder_hidden"],
        in_key=payload["observation_key"],
    )
    policy = make_policy(payload["latent_dim"], spec, payload["actor_hidden"])
    actor = make_actor(encoder, policy)
    actor.load_state_dict(payload["state_dict"])
    return actor.to(device), payload
