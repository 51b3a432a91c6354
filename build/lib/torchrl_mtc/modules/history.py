r"""History-based policies: the actor reads the last H observations of its episode.

The paper's appendix ablation "Ablations on History-based Policies" (Finger Spin: MTC-history,
SAC-history) gives the policy the last H observations instead of the current one. Here:

* At collection and evaluation time the env stacks them: :func:`with_observation_history`
  appends TorchRL's :class:`~torchrl.envs.CatFrames` (``padding="constant"``, value 0), which
  writes ``<observation>_history`` = :math:`[s_{t-H+1}, \dots, s_t]` (``[H * D]``, oldest first)
  and fills the slots before the episode's first step with zeros; the observation itself is
  left as it is, for the critic.
* MTC's actor (:class:`HistoryEncoder` then the policy) encodes each of the H observations with
  the state encoder and gives the policy the H latents concatenated,
  :math:`\pi_\phi(a_t \mid z_{t-H+1}, \dots, z_t)` with :math:`z_k \sim f_\theta(z \mid s_k)`:
  the encoder keeps its per-state meaning, the one the total-correlation bound reads.
* Plain SAC's actor is its MLP on the stacked observation.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs import CatFrames, EnvBase

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.modules.encoder import GaussianEncoder

#: The policy's input in MTC's history actor: the H latents concatenated, ``[H * dz]``.
LATENT_HISTORY_KEY = "latent_history"


def history_key(observation_key: NestedKey) -> NestedKey:
    """The entry holding the last H values of ``observation_key``: ``"observation_history"``.

    Examples:
        >>> history_key("observation"), history_key(("agent", "observation"))
        ('observation_history', ('agent', 'observation_history'))
    """
    if isinstance(observation_key, str):
        return f"{observation_key}_history"
    *parents, leaf = observation_key
    return (*parents, f"{leaf}_history")


def observation_history(history: int, observation_key: NestedKey = "observation") -> CatFrames:
    """The env transform that stacks the last ``history`` observations, zero-padded.

    Writes :func:`history_key` (``[history * D]``, the oldest observation first) next to the
    observation; after a reset the slots before the episode's first observation hold zeros.
    """
    check_positive_int("policy_history", history)
    return CatFrames(
        N=history,
        dim=-1,
        in_keys=[observation_key],
        out_keys=[history_key(observation_key)],
        padding="constant",
        padding_value=0.0,
    )


def with_observation_history(
    env: EnvBase, history: int, observation_key: NestedKey = "observation"
) -> EnvBase:
    """``env`` with :func:`observation_history` appended, or ``env`` itself for ``history=1``.

    The env a history policy acts in, for collection and evaluation alike; a batched env stacks
    each sub-env's episode on its own (CatFrames resets the slots of the sub-envs that reset).

    Examples:
        >>> from torchrl_mtc.envs import make_env
        >>> env = with_observation_history(make_env("dmc", "spin", domain="finger"), 3)
        >>> env.observation_spec["observation_history"].shape
        torch.Size([27])
    """
    check_positive_int("policy_history", history)
    if history == 1:
        return env
    return env.append_transform(observation_history(history, observation_key))


class HistoryEncoder(TensorDictModuleBase):
    r"""The state encoder on each of the last H observations, the latents concatenated.

    Reads ``[..., H * D]`` stacked observations (oldest first, as :func:`observation_history`
    writes them), encodes each, :math:`z_k \sim f_\theta(z \mid s_k)` for
    :math:`k = t-H+1, \dots, t` (a zero observation where the episode had not started), and
    writes :math:`[z_{t-H+1}, \dots, z_t]` as ``[..., H * dz]``. Each :math:`z_k` is a sample
    under ``ExplorationType.RANDOM`` and the mean otherwise, as
    :meth:`GaussianEncoder.encode` draws it.

    Args:
        encoder: the per-state encoder (flat observations; no pixel trunk).
        history: H.

    Keyword Args:
        in_key: the stacked observations. Defaults to the :func:`history_key` of the encoder's.
        out_key: the concatenated latents. Defaults to :data:`LATENT_HISTORY_KEY`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> encoder = GaussianEncoder(in_features=9, latent_dim=4)
        >>> stacked = HistoryEncoder(encoder, 3)
        >>> out = stacked(TensorDict({"observation_history": torch.randn(5, 27)}, [5]))
        >>> out["latent_history"].shape
        torch.Size([5, 12])
    """

    def __init__(
        self,
        encoder: GaussianEncoder,
        history: int,
        *,
        in_key: NestedKey | None = None,
        out_key: NestedKey = LATENT_HISTORY_KEY,
    ) -> None:
        super().__init__()
        check_positive_int("policy_history", history)
        if encoder.trunk is not None:
            raise ValueError(
                "HistoryEncoder stacks flat state observations; an encoder with a trunk (pixels) "
                "already reads a stack of frames."
            )
        self.encoder = encoder
        self.history = history
        self.in_keys = [in_key if in_key is not None else history_key(encoder.in_keys[0])]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        stacked = tensordict.get(self.in_keys[0])
        if stacked.shape[-1] % self.history:
            raise ValueError(
                f"{self.in_keys[0]!r} has {stacked.shape[-1]} entries per step, not a whole "
                f"number of {self.history} stacked observations."
            )
        _, _, z = self.encoder.encode(stacked.unflatten(-1, (self.history, -1)))
        tensordict.set(self.out_keys[0], z.flatten(-2))
        return tensordict


def window_latents(
    z: torch.Tensor, padding: torch.Tensor, steps: torch.Tensor, history: int
) -> torch.Tensor:
    r"""The latents of the last ``history`` steps up to each of ``steps``, concatenated.

    ``z`` is ``[B, T, dz]`` (a slice's latents, oldest first), ``steps`` ``[B, K]`` indices into
    its time dimension and ``padding`` ``[B, history - 1, dz]`` the latents that stand in for
    the steps before the slice's first. Returns ``[B, K, history * dz]``:
    :math:`[z_{t-H+1}, \dots, z_t]` for each ``t`` in ``steps``, with ``padding[:, s + H - 1]``
    at a step :math:`s < 0`.

    Examples:
        >>> z = torch.arange(4.0).reshape(1, 4, 1)  # z_0..z_3 of one slice, dz = 1
        >>> window_latents(z, torch.full((1, 2, 1), -1.0), torch.tensor([[1, 3]]), 3)
        tensor([[[-1.,  0.,  1.],
                 [ 1.,  2.,  3.]]])
    """
    padded = torch.cat([padding, z], dim=1)
    positions = steps.unsqueeze(-1) + torch.arange(history, device=steps.device)
    rows = torch.arange(z.shape[0], device=steps.device).view(-1, 1, 1)
    return padded[rows, positions].flatten(-2)
