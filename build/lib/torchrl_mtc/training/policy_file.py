"""A self-contained policy file: the trained actor and the network description that rebuilds it.

It holds plain tensors, numbers and strings only and loads with ``weights_only=True``, so a
policy received from someone else cannot run code. The evaluation recipe needs nothing else:
no training config, no checkpoint. Training checkpoints embed the same payload, so the actor of
a checkpoint loads the same way.

The :class:`NetworkSpec` says which observations the actor reads, its ``policy_history``
included: an evaluation env built for a history policy stacks them with
:meth:`NetworkSpec.stack_history`. Files written before that field existed load with
``policy_history=1``, the policies they hold.

The file also records the actor's modules (their names and classes: an activation is a module)
and the env entries its observation concatenates, in order. Weights of the same keys and shapes
from another network (a Tanh MLP where the spec builds ReLU) then refuse to load instead of
acting otherwise, and an evaluation env that orders the entries otherwise is refused
(:func:`recorded_observation_keys`). Files of version 3, written by this library's training
before these records existed, load as before.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import Bounded, TensorSpec
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.training.checkpoint import atomic_torch_save, safe_load

POLICY_FORMAT = "torchrl-mtc-policy"
POLICY_VERSION = 4
READABLE_VERSIONS = (3, POLICY_VERSION)
"""Version 3: the files written before the actor's modules and observation entries were recorded."""

PAYLOAD_KEYS = ("format", "version", "networks", "action_low", "action_high", "state_dict", "metadata")
"""The entries of every policy payload; version 4 adds ``modules`` and ``observation_keys``."""

METADATA_KEYS = ("task", "algo", "seed", "env")
"""The metadata that ``recipes/evaluate.py`` reads: ``task`` (the task's name), ``algo`` (the
method) and ``seed``, the labels of its rows, and ``env``, the env config of a policy file
outside a run folder (``name``, ``family``, ``task``, ``episode_length``, and ``domain`` and
``options`` where the family takes them, as in ``configs/env/<family>/<task>.yaml``)."""


def actor_modules(actor: nn.Module) -> list[list[str]]:
    """``[name, class]`` of every module of ``actor``, itself first; a probabilistic module's class
    names its distribution too, e.g. ``"SafeProbabilisticModule(TanhNormal)"``."""
    rows = []
    for name, module in actor.named_modules():
        kind = type(module).__name__
        distribution = getattr(module, "distribution_class", None)
        if isinstance(distribution, type):
            kind = f"{kind}({distribution.__name__})"
        rows.append([name, kind])
    return rows


def policy_payload(
    spec: NetworkSpec,
    actor: ProbabilisticActor,
    action_spec: TensorSpec,
    metadata: Mapping[str, Any] | None = None,
    *,
    observation_keys: Sequence[NestedKey] | None = None,
) -> dict[str, Any]:
    """The actor's weights and modules with its :class:`NetworkSpec`, action bounds, the entries
    its observation concatenates (``observation_keys``, in order, or ``None``: not recorded) and
    ``metadata`` (:data:`METADATA_KEYS` for the evaluation recipe)."""
    return {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "networks": spec.to_dict(),
        "action_low": action_spec.space.low.detach().cpu().clone(),
        "action_high": action_spec.space.high.detach().cpu().clone(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()},
        "metadata": dict(metadata or {}),
        "modules": actor_modules(actor),
        "observation_keys": None if observation_keys is None else list(observation_keys),
    }


def save_policy(
    path: str | Path,
    spec: NetworkSpec,
    actor: ProbabilisticActor,
    action_spec: TensorSpec,
    metadata: Mapping[str, Any] | None = None,
    *,
    observation_keys: Sequence[NestedKey] | None = None,
) -> Path:
    """Writes :func:`policy_payload` to ``path`` (atomically), once it rebuilds ``actor``.

    Args:
        path: the file to write.
        spec: the networks' description; ``spec.build_actor(action_spec)`` must build a network
            of ``actor``'s modules and weight shapes.
        actor: the trained actor.
        action_spec: its action bounds.
        metadata: what the file says about its run; the evaluation recipe reads
            :data:`METADATA_KEYS`.
        observation_keys: the entries that the policy's observation concatenates, in order
            (:func:`~torchrl_mtc.envs.concatenated_observation_keys` of its env).

    Raises:
        ValueError: when ``spec`` rebuilds another network than ``actor`` (naming the first
            module or weight that differs); nothing is written then.
    """
    path = Path(path)
    payload = policy_payload(spec, actor, action_spec, metadata, observation_keys=observation_keys)
    with torch.random.fork_rng(devices=[]):  # rebuilding draws initial weights
        actor_from_payload(payload, source=f"the actor given for {path}")
    atomic_torch_save(payload, path)
    return path


def actor_from_payload(
    payload: Any, device: torch.device | str = "cpu", source: str = "the payload"
) -> ProbabilisticActor:
    """Rebuilds the actor of a :func:`policy_payload` (from a policy file or a checkpoint).

    Raises:
        ValueError: when ``payload`` is not a torchrl-mtc policy of a readable format version,
            lacks one of :data:`PAYLOAD_KEYS`, or holds weights or modules of another network
            than its :class:`NetworkSpec` builds (the message names the first difference).
    """
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{source} is not a torchrl-mtc policy (format {POLICY_FORMAT!r}).")
    if payload.get("version") not in READABLE_VERSIONS:
        raise ValueError(
            f"{source} has policy format version {payload.get('version')!r}; this library reads "
            f"versions {list(READABLE_VERSIONS)}."
        )
    missing = [key for key in PAYLOAD_KEYS if key not in payload]
    if missing:
        raise ValueError(f"{source} lacks {missing}; a torchrl-mtc policy holds {list(PAYLOAD_KEYS)}.")
    low, high = payload["action_low"], payload["action_high"]
    actor = network_spec(payload).build_actor(Bounded(low, high, shape=low.shape))
    if "modules" in payload:
        _check_modules(payload["modules"], actor_modules(actor), source)
    _check_weights(payload["state_dict"], actor.state_dict(), source)
    actor.load_state_dict(payload["state_dict"])
    return actor.to(device)


def _check_modules(saved: list[list[str]], built: list[list[str]], source: str) -> None:
    """Raises a ``ValueError`` naming the first module where the saved network is not the rebuilt one."""
    for (saved_name, saved_kind), (built_name, built_kind) in zip(saved, built, strict=False):
        if (saved_name, saved_kind) != (built_name, built_kind):
            raise ValueError(
                f"{source} holds another network than its NetworkSpec builds: module "
                f"{saved_name or '<actor>'!r} is {saved_kind} in the file, but the rebuilt actor has "
                f"{built_name or '<actor>'!r} {built_kind}."
            )
    if len(saved) != len(built):
        name, kind = (saved if len(saved) > len(built) else built)[min(len(saved), len(built))]
        where = "the file's network" if len(saved) > len(built) else "the rebuilt actor"
        raise ValueError(
            f"{source} holds another network than its NetworkSpec builds: only {where} has "
            f"module {name!r} ({kind})."
        )


def _check_weights(saved: Mapping[str, torch.Tensor], built: Mapping[str, torch.Tensor], source: str) -> None:
    """Raises a ``ValueError`` naming the first weight missing, extra or of another shape."""
    for key, value in built.items():
        if key not in saved:
            raise ValueError(f"{source} holds no weight {key!r}, which the rebuilt actor has.")
        if tuple(saved[key].shape) != tuple(value.shape):
            raise ValueError(
                f"{source} holds {key!r} of shape {list(saved[key].shape)}; the rebuilt actor's is "
                f"{list(value.shape)}."
            )
    extra = [key for key in saved if key not in built]
    if extra:
        raise ValueError(f"{source} holds weights the rebuilt actor has not: {extra}.")


def recorded_observation_keys(payload: Mapping[str, Any]) -> tuple[NestedKey, ...] | None:
    """The entries that the observation of a :func:`policy_payload`'s actor concatenates, in
    order; ``None`` where the file does not record them (version 3, or not given)."""
    keys = payload.get("observation_keys")
    return None if keys is None else tuple(key if isinstance(key, str) else tuple(key) for key in keys)


def policy_metadata(payload: Mapping[str, Any], keys: Sequence[str], source: str) -> dict[str, Any]:
    """``keys`` of the payload's metadata.

    Raises:
        ValueError: naming the first key that the metadata lacks.
    """
    metadata = payload.get("metadata") or {}
    for key in keys:
        if key not in metadata:
            raise ValueError(
                f"the metadata of {source} lacks {key!r}; give save_policy metadata with "
                f"{list(METADATA_KEYS)} (see torchrl_mtc.training.policy_file.METADATA_KEYS)."
            )
    return {key: metadata[key] for key in keys}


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
