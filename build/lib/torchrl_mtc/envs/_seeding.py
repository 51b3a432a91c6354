"""Randomness of the perturbation transforms, seeded through the env they perturb."""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform

from torchrl_mtc.envs._mujoco import find_numpy_rng


def _canonical_bytes(value: Any) -> bytes:
    if isinstance(value, dict):
        return b"{" + b",".join(
            key.encode() + b":" + _canonical_bytes(value[key]) for key in sorted(value)
        ) + b"}"
    if isinstance(value, np.ndarray):
        return value.tobytes()
    return repr(value).encode()


def rng_fingerprint(rng: np.random.RandomState | np.random.Generator) -> int:
    """A 63-bit digest of a numpy RNG's state; reading it does not advance the RNG."""
    if isinstance(rng, np.random.RandomState):
        state = rng.get_state(legacy=False)
    else:
        state = rng.bit_generator.state
    return int.from_bytes(hashlib.blake2b(_canonical_bytes(state), digest_size=8).digest()) >> 1


def _derive_seed(seed: int, salt: str) -> int:
    digest = hashlib.blake2b(f"{seed}/{salt}".encode(), digest_size=8).digest()
    return int.from_bytes(digest) >> 1


class EnvSeededTransform(Transform):
    """Base class for transforms that draw random numbers, seeded through their env.

    Each transform owns a CPU :class:`torch.Generator`. TorchRL's
    ``TransformedEnv.set_seed`` only seeds the base env, so the transform
    follows the base env's own RNG instead: before each reset it checks the
    numpy RNG of the simulator (``task.random`` in dm_control,
    ``unwrapped.np_random`` in gymnasium), and when that object is new, i.e.
    the env was seeded or built since the last reset, it re-seeds its generator
    from a fingerprint of that RNG's state. The fingerprint only reads the
    state, so the env's initial states are the same with and without the
    perturbation. Hence ``env.set_seed(s)`` fixes the perturbation sequence,
    each :class:`~torchrl.envs.ParallelEnv` worker (seeded ``s``, then the
    following seeds) draws its own, and the generator then runs on across
    episodes until the env is seeded again.

    ``seed_salt`` names the transform in the derived seed, so that two
    transforms of one env draw different numbers. Where no simulator RNG is
    found (e.g. a transform placed outside a batched env), the generator keeps
    the seed derived from :func:`torch.initial_seed` at construction, or one
    given to :meth:`_set_seed`.
    """

    def __init__(self, *, seed_salt: str, **keys: Any) -> None:
        super().__init__(**keys)
        self._seed_salt = seed_salt
        self._generator = torch.Generator()
        self._seeded_from: np.random.RandomState | np.random.Generator | None = None
        self._set_seed(torch.initial_seed())

    def _set_seed(self, seed: int) -> None:
        """Seeds the transform's generator (mixed with the transform's salt)."""
        self._generator.manual_seed(_derive_seed(seed, self._seed_salt))

    def _attached_env(self) -> EnvBase | None:
        try:
            return self.container
        except ValueError:  # in a Compose that is not attached to an env yet
            return None

    def _follow_env_seed(self) -> None:
        env = self._attached_env()
        rng = None if env is None else find_numpy_rng(env)
        if rng is not None and rng is not self._seeded_from:
            self._seeded_from = rng
            self._set_seed(rng_fingerprint(rng))

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        self._follow_env_seed()
        return super()._reset_env_preprocess(tensordict)

    def clone(self) -> EnvSeededTransform:
        copy = super().clone()
        copy._generator = torch.Generator()
        copy._generator.set_state(self._generator.get_state())
        return copy

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_seeded_from"] = None
        return state
