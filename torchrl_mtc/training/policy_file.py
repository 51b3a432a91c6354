"""A self-contained policy file: the trained actor and the network description that rebuilds it.

It holds plain tensors, numbers and strings only and loads with ``weights_only=True``, so a
policy received from someone else cannot run code. The evaluation recipe needs nothing else:
no training config, no checkpoint. Training checkpoints embed the same payload, so the actor of
a checkpoint loads the same way.

The :class:`NetworkSpec` says which observations the actor reads, its ``policy_history``
included: an evaluation env built for a history policy stacks them with
:meth:`NetworkSpec.stack_history`. Files written before that field existed load with
``policy_history=1``, the policies they hold.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.data import Bounded, TensorSpec
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.training.checkpoint import atomic_torch_save, safe_load

POLICY_FORMAT = "torchrl-mtc-policy"
POLICY_VERSION = 3


def policy_payload(
    spec: NetworkSpec,
    actor: ProbabilisticActor,
    action_spec: TensorSpec,
    metadata: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The actor's weights with its :class:`NetworkSpec`, action bounds and ``metadata``."""
    return {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "networks": spec.to_dict(),
        "action_low": action_spec.space.low.detach().cpu().clone(),
        "action_high": action_spec.space.high.detach().cpu().clone(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()},
        "metadata": dict(metadata or {}),
    }


def save_policy(
    path: str | Path,
    spec: NetworkSpec,
    actor: ProbabilisticActor,
    action_spec: TensorSpec,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Writes :func:`policy_payload` to ``path`` (atomically)."""
    path = Path(path)
    atomic_torch_save(policy_payload(spec, actor, action_spec, metadata), path)
    return path


def actor_from_payload(
    payload: Any, device: torch.device | str = "cpu", source: str = "the payload"
) -> ProbabilisticActor:
    """Rebuilds the actor of a :func:`policy_payload` (from a policy file or a checkpoint).

    Raises:
        ValueError: when ``payload`` is not a torchrl-mtc policy of this format version.
    """
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{source} is not a torchrl-mtc policy (format {POLICY_FORMAT!r}).")
    if payload.get("version") != POLICY_VERSION:
        raise ValueError(
            f"{source} has policy format version {payload.get('version')!r}; this library reads "
            f"version {POLICY_VERSION}."
        )
    low, high = payload["action_low"], payload["action_high"]
    actor = network_spec(payload).build_actor(Bounded(low, high, shape=low.shape))
    actor.load_state_dict(payload["state_dict"])
    return actor.to(device)


def network_spec(payload: Mapping[str, Any]) -> NetworkSpec:
    """The :class:`NetworkSpec` stored in a :func:`policy_payload`."""
    return NetworkSpec.from_dict(payload["networks"])


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[ProbabilisticActor, dict[str, Any]]:
    """Rebuilds the actor saved by :func:`save_policy`; returns ``(actor, payload)``.

    Raises:
        ValueError: when the file is not a torchrl-mtc policy file.
    """
    payload = safe_load(path)
    return actor_from_payload(payload, device, source=str(path)), payload
