"""``NetworkSpec``: the one description of MTC's networks, from build to policy file to load.

A spec holds the observation the networks read (key and shape) and every size. It builds the
whole set for training (:meth:`NetworkSpec.build`) or the actor alone for acting
(:meth:`NetworkSpec.build_actor`), and it travels as plain numbers and strings inside
checkpoints and policy files (:meth:`NetworkSpec.to_dict` / :meth:`NetworkSpec.from_dict`), so a
policy is rebuilt from its file alone.

The observation decides the architecture: a flat vector (``[D]``) feeds the encoder and the
critic directly; an image stack (``[3 * frames, size, size]``) goes through the SAC-AE
convolutional trunk that the critic trains and the encoder reads (``pixel_trunk`` sizes).
``policy_history`` H > 1 (state vectors) makes the actor read the last H observations of its
episode (:mod:`torchrl_mtc.modules.history`); :meth:`NetworkSpec.stack_history` gives an env
the stacking the actor needs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from tensordict.utils import NestedKey
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor, ValueOperator

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.modules.actor_critic import (
    MTCNetworks,
    latent_policy,
    make_actor,
    make_critic,
    make_sac_actor,
)
from torchrl_mtc.modules.encoder import DetachedTrunk, GaussianEncoder
from torchrl_mtc.modules.history import history_key, with_observation_history
from torchrl_mtc.modules.pixels import SACAEConvTrunk, make_pixel_critic
from torchrl_mtc.modules.predictors import ActionPredictor, LatentDynamicsPredictor
from torchrl_mtc.modules.rpc import make_rpc_actor, make_rpc_networks

#: The network families a spec builds (see ``NetworkSpec.architecture``).
ARCHITECTURES = ("mtc", "sac", "rpc")


@dataclass(frozen=True)
class PixelTrunkSizes:
    """Sizes of the SAC-AE convolutional trunk (:class:`~torchrl_mtc.modules.pixels.SACAEConvTrunk`)."""

    feature_dim: int = 50
    num_conv_layers: int = 4
    num_filters: int = 32

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            check_positive_int(f"pixel_trunk.{name}", value)


@dataclass(frozen=True)
class NetworkSpec:
    """The observation MTC's networks read and their sizes (paper defaults).

    Args:
        observation_key: the observation entry, e.g. ``"observation"`` or ``"pixels"``.
        observation_shape: its shape without batch dims: ``[D]`` for a state vector,
            ``[3 * frames, size, size]`` (uint8) for stacked RGB frames.
        latent_dim: dz (paper: 30 for states, 50 for pixels).
        encoder_hidden, actor_hidden, critic_hidden: MLP hidden sizes.
        predictor_lstm_hidden, predictor_mlp_hidden: sizes of both history predictors.
        architecture: ``"mtc"``: the actor reads the latent of MTC's stochastic encoder;
            ``"sac"``: plain SAC, an MLP actor on the observation (on the trunk's features for
            pixels); ``"rpc"``: RPC-Orig's networks (:mod:`torchrl_mtc.modules.rpc`: its encoder,
            a policy on the latent, ``actor_hidden`` may be empty for its linear policy, and its
            residual predictor of sizes ``predictor_mlp_hidden``; states only).
        dynamics_predictor, action_predictor: whether to build each predictor.
        pixel_trunk: trunk sizes, used when the observation is an image stack.
        policy_history: H, the observations the actor reads: the current one (1, the paper's
            policies), or the last H of its episode, zero-padded at its start, stacked under
            :attr:`actor_observation_key` (the appendix's history-based ablations): MTC's
            policy reads the encoder's latents of the H observations, plain SAC's MLP the H
            observations. The critic reads the current observation. State vectors only, and
            not ``"rpc"``.
        action_key: the entry the actor writes and the critic reads (``MTCLoss.set_keys(action=...)``
            and the env's action key must name it too); not ``"rpc"``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> spec = NetworkSpec("observation", (9,), actor_hidden=(32,), critic_hidden=(32,))
        >>> networks = spec.build(Bounded(-1.0, 1.0, shape=(2,)))
        >>> networks.trunk is None, NetworkSpec.from_dict(spec.to_dict()) == spec
        (True, True)
        >>> pixels = NetworkSpec("pixels", (9, 84, 84), latent_dim=50, actor_hidden=(32,),
        ...                      critic_hidden=(32,), dynamics_predictor=False, action_predictor=False)
        >>> type(pixels.build(Bounded(-1.0, 1.0, shape=(2,))).trunk).__name__
        'SACAEConvTrunk'
    """

    observation_key: str
    observation_shape: tuple[int, ...]
    latent_dim: int = 30
    encoder_hidden: tuple[int, ...] = (256, 256)
    actor_hidden: tuple[int, ...] = (1024, 1024)
    critic_hidden: tuple[int, ...] = (1024, 1024)
    predictor_lstm_hidden: int = 256
    predictor_mlp_hidden: tuple[int, ...] = (256, 256)
    architecture: str = "mtc"
    dynamics_predictor: bool = True
    action_predictor: bool = True
    pixel_trunk: PixelTrunkSizes = field(default_factory=PixelTrunkSizes)
    policy_history: int = 1
    action_key: str = "action"

    def __post_init__(self) -> None:
        for name in ("observation_shape", "encoder_hidden", "actor_hidden", "critic_hidden", "predictor_mlp_hidden"):
            object.__setattr__(self, name, tuple(int(n) for n in getattr(self, name)))
        if isinstance(self.pixel_trunk, Mapping):
            object.__setattr__(self, "pixel_trunk", PixelTrunkSizes(**self.pixel_trunk))
        if len(self.observation_shape) not in (1, 3):
            raise ValueError(
                f"observation {self.observation_key!r} has shape {list(self.observation_shape)}: "
                "the networks read a flat vector [D] or stacked RGB frames [3 * frames, size, size]."
            )
        if self.is_pixels:
            channels, height, width = self.observation_shape
            if channels % 3 or height != width:
                raise ValueError(
                    f"pixel observation {self.observation_key!r} has shape {list(self.observation_shape)}; "
                    "expected square stacked RGB frames [3 * frames, size, size]."
                )
        check_positive_int("latent_dim", self.latent_dim)
        check_positive_int("predictor_lstm_hidden", self.predictor_lstm_hidden)
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"architecture={self.architecture!r} is unknown; choose one of {ARCHITECTURES}.")
        if self.architecture != "mtc" and (self.dynamics_predictor or self.action_predictor):
            raise ValueError(
                f"the history predictors model MTC's encoder latents: architecture={self.architecture!r} "
                "needs dynamics_predictor=False and action_predictor=False."
            )
        if self.architecture == "rpc" and self.is_pixels:
            raise ValueError("architecture='rpc' (RPC-Orig) reads state vectors, not pixels.")
        check_positive_int("policy_history", self.policy_history)
        if self.action_key != "action" and self.architecture == "rpc":
            raise ValueError(f"action_key={self.action_key!r}: RPC-Orig's networks write 'action' only.")
        if self.policy_history > 1 and (self.is_pixels or self.architecture == "rpc"):
            raise ValueError(
                f"policy_history={self.policy_history} stacks state vectors for the MTC and SAC "
                f"actors; observation {self.observation_key!r} of shape "
                f"{list(self.observation_shape)} with architecture={self.architecture!r} takes "
                "policy_history=1."
            )

    @property
    def is_pixels(self) -> bool:
        """Whether the observation is a stack of images (and a convolutional trunk is built)."""
        return len(self.observation_shape) == 3

    @property
    def actor_observation_key(self) -> NestedKey:
        """The entry the actor reads: the observation, or its stacked last ``policy_history``."""
        if self.policy_history == 1:
            return self.observation_key
        return history_key(self.observation_key)

    def stack_history(self, env: EnvBase) -> EnvBase:
        """``env`` with the observation stacking the actor reads (``env`` itself for H = 1).

        The training and evaluation envs of a history policy go through it, so that the actor
        sees the same stack wherever it acts.
        """
        return with_observation_history(env, self.policy_history, self.observation_key)

    @property
    def frame_stack(self) -> int | None:
        """Frames per observation of a pixel spec, ``None`` for a state vector."""
        return self.observation_shape[0] // 3 if self.is_pixels else None

    def build(self, action_spec: TensorSpec) -> MTCNetworks:
        """Encoder, policy, collection actor, critic and the predictors asked for."""
        if self.architecture == "rpc":
            return make_rpc_networks(
                self.observation_shape[0],
                action_spec,
                self.latent_dim,
                encoder_hidden=self.encoder_hidden,
                predictor_hidden=self.predictor_mlp_hidden,
                policy_hidden=self.actor_hidden,
                critic_hidden=self.critic_hidden,
                observation_key=self.observation_key,
            )
        trunk, features = self._trunk()
        action_dim = action_spec.shape[-1]
        if self.architecture == "sac":
            actor = self._sac_actor(action_spec, trunk, features)
            return MTCNetworks(None, actor, actor, self._critic(trunk, features, action_dim), None, None)
        # the order in which earlier releases drew the weights, so that a seed keeps its networks
        critic = None if trunk is None else self._critic(trunk, features, action_dim)
        encoder, policy, actor = self._mtc_actor(action_spec, trunk, features)
        if critic is None:
            critic = self._critic(trunk, features, action_dim)
        sizes = (self.latent_dim, action_dim, self.predictor_lstm_hidden, self.predictor_mlp_hidden)
        return MTCNetworks(
            encoder=encoder,
            policy=policy,
            actor=actor,
            qvalue=critic,
            dynamics_predictor=LatentDynamicsPredictor(*sizes) if self.dynamics_predictor else None,
            action_predictor=ActionPredictor(*sizes) if self.action_predictor else None,
        )

    def build_actor(self, action_spec: TensorSpec) -> ProbabilisticActor:
        """The observation -> action actor alone (no critic, no predictors).

        Its ``state_dict`` has the keys of ``build(action_spec).actor``'s.
        """
        if self.architecture == "rpc":
            return make_rpc_actor(
                self.observation_shape[0],
                action_spec,
                self.latent_dim,
                encoder_hidden=self.encoder_hidden,
                policy_hidden=self.actor_hidden,
                observation_key=self.observation_key,
            )
        trunk, features = self._trunk()
        if self.architecture == "sac":
            return self._sac_actor(action_spec, trunk, features)
        return self._mtc_actor(action_spec, trunk, features)[2]

    def _trunk(self) -> tuple[DetachedTrunk | None, int]:
        """A new detached pixel trunk and its feature size, or ``(None, observation size)``."""
        if not self.is_pixels:
            return None, self.observation_shape[0]
        channels, size, _ = self.observation_shape
        trunk = SACAEConvTrunk(
            channels,
            self.pixel_trunk.feature_dim,
            self.pixel_trunk.num_conv_layers,
            self.pixel_trunk.num_filters,
            size,
        )
        return DetachedTrunk(trunk), self.pixel_trunk.feature_dim

    def _mtc_actor(
        self, action_spec: TensorSpec, trunk: DetachedTrunk | None, features: int
    ) -> tuple[GaussianEncoder, ProbabilisticActor, ProbabilisticActor]:
        """MTC's encoder, the policy on its latent, and the actor of both."""
        encoder = GaussianEncoder(
            features, self.latent_dim, self.encoder_hidden, in_keys=[self.observation_key], trunk=trunk
        )
        policy = latent_policy(self.latent_dim, action_spec, self.actor_hidden, self.policy_history, self.action_key)
        return encoder, policy, make_actor(encoder, policy, history=self.policy_history)

    def _sac_actor(
        self, action_spec: TensorSpec, trunk: DetachedTrunk | None, features: int
    ) -> ProbabilisticActor:
        return make_sac_actor(
            self.policy_history * features,
            action_spec,
            self.actor_hidden,
            observation_key=self.actor_observation_key,
            trunk=trunk,
            action_key=self.action_key,
        )

    def _critic(self, trunk: DetachedTrunk | None, features: int, action_dim: int) -> ValueOperator:
        """Q(s, a) on the current observation: an MLP, or on pixels a head on the shared trunk."""
        keys = {"observation_key": self.observation_key, "action_key": self.action_key}
        if trunk is None:
            return make_critic(features, action_dim, self.critic_hidden, **keys)
        return make_pixel_critic(trunk.trunk, action_dim, self.critic_hidden, **keys)

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers, strings, lists and dicts (safe inside ``weights_only`` files)."""
        values = asdict(self)
        return {key: list(value) if isinstance(value, tuple) else value for key, value in values.items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> NetworkSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise."""
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown network spec keys {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}.")
        return cls(**values)


def make_mtc_networks(
    observation_dim: int,
    action_spec: TensorSpec,
    *,
    observation_key: NestedKey = "observation",
    **sizes: Any,
) -> MTCNetworks:
    r"""MTC's networks on a flat ``observation_key`` entry of ``observation_dim`` features, with the
    paper's sizes unless ``sizes`` (the size fields of :class:`NetworkSpec`: ``latent_dim``,
    ``actor_hidden``, ``policy_history``, ``action_predictor``, ...) say otherwise:
    ``NetworkSpec(observation_key, (observation_dim,), **sizes).build(action_spec)``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> nets = make_mtc_networks(9, spec, actor_hidden=(64, 64), critic_hidden=(64, 64))
        >>> sorted(k for k, v in vars(nets).items() if v is not None)
        ['action_predictor', 'actor', 'dynamics_predictor', 'encoder', 'policy', 'qvalue']
    """
    return NetworkSpec(observation_key, (observation_dim,), **sizes).build(action_spec)


def make_pixel_mtc_networks(
    action_spec: TensorSpec,
    frame_stack: int = 3,
    latent_dim: int = 50,
    *,
    image_size: int = 84,
    feature_dim: int = 50,
    num_conv_layers: int = 4,
    num_filters: int = 32,
    observation_key: NestedKey,
    **sizes: Any,
) -> MTCNetworks:
    """MTC's networks on ``frame_stack`` stacked RGB frames of ``image_size`` (paper, appendix
    "Image-based DMC Tasks"): :class:`NetworkSpec` on ``[3 * frame_stack, image_size, image_size]``.

    One :class:`~torchrl_mtc.modules.pixels.SACAEConvTrunk` is shared: the critic
    (:func:`~torchrl_mtc.modules.pixels.make_pixel_critic`) trains it, the encoder reads it
    through :class:`DetachedTrunk` before its own MLP. The result plugs into ``MTCLoss``
    unchanged; build the optimizers from the loss's ``parameter_groups()`` (the critic's group
    steps the trunk). The trunk is ``networks.trunk``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> nets = make_pixel_mtc_networks(Bounded(-1.0, 1.0, shape=(2,)), actor_hidden=(32,),
        ...                                critic_hidden=(32,), observation_key="pixels")
        >>> td = nets.actor(TensorDict({"pixels": torch.zeros(3, 9, 84, 84, dtype=torch.uint8)}, [3]))
        >>> td["action"].shape, td["z"].shape
        (torch.Size([3, 2]), torch.Size([3, 50]))
    """
    check_positive_int("frame_stack", frame_stack)
    return NetworkSpec(
        observation_key,
        (3 * frame_stack, image_size, image_size),
        latent_dim=latent_dim,
        pixel_trunk=PixelTrunkSizes(feature_dim, num_conv_layers, num_filters),
        **sizes,
    ).build(action_spec)
