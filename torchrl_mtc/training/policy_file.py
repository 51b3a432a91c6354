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
from torchrl_mtc.modules.pixels import make_pixel_mtc_networks
from torchrl_mtc.training.checkpoint import atomic_torch_save, safe_load

POLICY_FORMAT = "torchrl-mtc-policy"
POLICY_VERSION = 2


def save_policy(
    path: str | Path,
    networks: MTCNetworks,
    *,
    observation_shape: Sequence[int],
    encoder_hidden: Sequence[int],
    actor_hidden: Sequence[int],
    pixel_trunk: Mapping[str, int] | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Writes the actor (encoder + policy) of ``networks`` with its sizes and action bounds.

    ``pixel_trunk`` holds the keyword arguments of :class:`~torchrl_mtc.modules.pixels.SACAEConvTrunk`
    (``frame_stack``, ``feature_dim``, ``num_conv_layers``, ``num_filters``, ``image_size``) for a
    pixel policy; ``None`` for a policy on a flat observation vector.
    """
    action_spec = networks.policy.spec[networks.policy.dist_sample_keys[0]]
    shape = [int(n) for n in observation_shape]
    payload = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "observation_key": networks.encoder.in_keys[0],
        "observation_shape": shape,
        "observation_dim": shape[-1] if pixel_trunk is None else None,
        "pixel_trunk": None if pixel_trunk is None else {k: int(v) for k, v in pixel_trunk.items()},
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
    if payload["pixel_trunk"] is not None:
        actor = make_pixel_mtc_networks(
            spec,
            latent_dim=payload["latent_dim"],
            encoder_hidden=payload["encoder_hidden"],
            actor_hidden=payload["actor_hidden"],
            critic_hidden=(1,),
            dynamics_predictor=False,
            action_predictor=False,
            observation_key=payload["observation_key"],
            **payload["pixel_trunk"],
        ).actor
    else:
        encoder = GaussianEncoder(
            payload["observation_dim"],
            payload["latent_dim"],
            payload["encoder_hidden"],
            in_key=payload["observation_key"],
        )
        actor = make_actor(encoder, make_policy(payload["latent_dim"], spec, payload["actor_hidden"]))
    actor.load_state_dict(payload["state_dict"])
    return actor.to(device), payload
