"""History-based predictors of the MTC variational distribution.

Both predictors share one shape (paper, appendix "Prediction models"): a one-layer LSTM
(hidden 256) over the history, then a 3-layer MLP with the encoder's architecture
(256-256-2*d), whose output is *normalised and then split* into the mean and the std of a
diagonal Gaussian. In code, "normalised" is a ``LayerNorm`` over the 2*d outputs (with its
learnable affine, so any scale stays reachable) before the split; the std half is a log-std
clamped to ``[log_std_min, log_std_max]`` (default [-10, 2]); that explicit floor keeps the
log-density ratios of the bound finite when a predictor is far off.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.cpu_capabilities import cpu_lstm_supports_bf16
from torchrl_mtc.modules._layers import (
    LOG_STD_MAX,
    LOG_STD_MIN,
    check_log_std_bounds,
    clamped_log_std,
    mlp,
)


class HistoryGaussianPredictor(nn.Module):
    """LSTM over a ``[*, T, input_dim]`` sequence, then MLP -> LayerNorm -> Gaussian(loc, scale).

    ``forward(inputs, index=None)`` returns the prediction after every step (``[*, T, d]``), or
    only after the steps ``index`` names: one step per sequence (``index: [*]`` gives ``[*, d]``)
    or K of them (``index: [*, K]`` gives ``[*, K, d]``). The MLP then runs on those positions
    only: MTC with K trained transitions per slice of T steps needs K of the T predictions.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        lstm_hidden: int = 256,
        mlp_hidden: Sequence[int] = (256, 256),
        log_std_min: float = LOG_STD_MIN,
        log_std_max: float = LOG_STD_MAX,
    ) -> None:
        super().__init__()
        check_positive_int("input_dim", input_dim)
        check_positive_int("output_dim", output_dim)
        check_positive_int("lstm_hidden", lstm_hidden)
        check_log_std_bounds(log_std_min, log_std_max)
        self.output_dim = output_dim
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max
        self.lstm = nn.LSTM(input_dim, lstm_hidden, num_layers=1, batch_first=True)
        self.head = mlp(lstm_hidden, 2 * output_dim, mlp_hidden)
        self.norm = nn.LayerNorm(2 * output_dim)

    def forward(
        self, inputs: torch.Tensor, index: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if inputs.dim() < 2:
            raise ValueError(
                f"expected inputs of shape [*, T, features] with a time dimension, got {tuple(inputs.shape)}."
            )
        batch_shape, steps = inputs.shape[:-2], inputs.shape[-2]
        hidden = self._lstm_outputs(inputs.reshape(-1, steps, inputs.shape[-1]))
        if index is not None:
            rows = torch.arange(hidden.shape[0], device=hidden.device).unsqueeze(-1)
            hidden = hidden[rows, index.reshape(hidden.shape[0], -1)]
            out_shape = index.shape
        else:
            out_shape = (*batch_shape, steps)
        loc, raw_log_std = self.norm(self.head(hidden)).chunk(2, dim=-1)
        scale = clamped_log_std(raw_log_std, self.log_std_min, self.log_std_max).exp()
        return loc.reshape(*out_shape, -1), scale.reshape(*out_shape, -1)

    def _lstm_outputs(self, inputs: torch.Tensor) -> torch.Tensor:
        """The LSTM's output sequence; in float32 where bfloat16 autocast cannot run it in bfloat16.

        Like an op on autocast's float32 list, the LSTM then runs at full precision inside a
        bfloat16 update: on a CPU without a bfloat16 fused LSTM
        (:func:`~torchrl_mtc.cpu_capabilities.cpu_lstm_supports_bf16`), where it would fail,
        and on CUDA, where autocast's cuDNN RNN wrapper casts to float16 whatever autocast's
        dtype, which would run it in float16 with no gradient scaler.
        """
        if isinstance(self.lstm, nn.LSTM) and _fused_lstm_runs_in_fp32(inputs.device.type):
            with torch.autocast(inputs.device.type, enabled=False):
                return self.lstm(inputs.float())[0]
        return self.lstm(inputs)[0]


def _fused_lstm_runs_in_fp32(device_type: str) -> bool:
    """Whether ``nn.LSTM`` under this device's bfloat16 autocast is run in float32 instead."""
    if device_type not in ("cpu", "cuda") or not torch.is_autocast_enabled(device_type):
        return False
    if torch.get_autocast_dtype(device_type) != torch.bfloat16:
        return False
    return device_type == "cuda" or not cpu_lstm_supports_bf16()


class _HistoryPredictorModule(TensorDictModuleBase):
    """TensorDict wrapper: reads ``(z, action)`` over ``[*, T]`` and writes per-step predictions
    of the latent or, with ``pairs_previous_action``, of the action."""

    #: the prediction's ``(loc, scale)`` entries by default
    default_out_keys: tuple[str, str]

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        lstm_hidden: int = 256,
        mlp_hidden: Sequence[int] = (256, 256),
        *,
        in_keys: Sequence[NestedKey] = ("z", "action"),
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__()
        out_keys = self.default_out_keys if out_keys is None else out_keys
        if len(in_keys) != 2 or len(out_keys) != 2:
            raise ValueError(
                f"in_keys must name (latent, action) and out_keys (loc, scale); got {list(in_keys)} and {list(out_keys)}."
            )
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.latent_dim = latent_dim
        self.action_dim = action_dim
        output_dim = action_dim if self.pairs_previous_action else latent_dim
        self.predictor = HistoryGaussianPredictor(
            latent_dim + action_dim, output_dim, lstm_hidden, mlp_hidden
        )

    #: whether step k of the sequence pairs z_k with the previous action a_{k-1} (a_0 = 0)
    pairs_previous_action: bool = False

    def sequence_inputs(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The LSTM's input sequence ``[*, T, dz + da]`` built from ``z`` and ``action``."""
        if self.pairs_previous_action:
            action = torch.cat([torch.zeros_like(action[..., :1, :]), action[..., :-1, :]], dim=-2)
        return torch.cat([z, action], dim=-1)

    def predict(
        self, z: torch.Tensor, action: torch.Tensor, index: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Gaussian prediction from histories ``z: [*, T, dz]``, ``action: [*, T, da]``."""
        return self.predictor(self.sequence_inputs(z, action), index)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims < 1:
            raise ValueError(
                f"{type(self).__name__} needs a time dimension: got batch_size={tuple(tensordict.batch_size)}."
            )
        loc, scale = self.predict(tensordict.get(self.in_keys[0]), tensordict.get(self.in_keys[1]))
        tensordict.set(self.out_keys[0], loc)
        tensordict.set(self.out_keys[1], scale)
        return tensordict


class LatentDynamicsPredictor(_HistoryPredictorModule):
    r"""History-based latent dynamics :math:`q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t})`.

    The LSTM reads ``[z_k, a_k]`` for k = 1..t; the output after step t predicts z_{t+1}.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> q_eta = LatentDynamicsPredictor(latent_dim=30, action_dim=2)
        >>> td = TensorDict({"z": torch.randn(4, 8, 30), "action": torch.rand(4, 8, 2)}, [4, 8])
        >>> q_eta(td)["next_z_pred_loc"].shape
        torch.Size([4, 8, 30])
    """

    default_out_keys = ("next_z_pred_loc", "next_z_pred_scale")


class ActionPredictor(_HistoryPredictorModule):
    r"""History-based action predictor :math:`q_\chi(a_t \mid z_{1:t}, a_{1:t-1})`.

    The LSTM reads ``[z_k, a_{k-1}]`` for k = 1..t with :math:`a_0 = 0` (the action before the
    first step of the history is not part of it); the output after step t predicts a_t.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> q_chi = ActionPredictor(latent_dim=30, action_dim=2)
        >>> td = TensorDict({"z": torch.randn(4, 8, 30), "action": torch.rand(4, 8, 2)}, [4, 8])
        >>> q_chi(td)["action_pred_loc"].shape
        torch.Size([4, 8, 2])
    """

    pairs_previous_action = True
    default_out_keys = ("action_pred_loc", "action_pred_scale")
