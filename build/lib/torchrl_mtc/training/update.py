"""One gradient update of a loss and its optimizers, eager, compiled whole, or CUDA-graphed."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from tensordict.nn import CudaGraphModule
from torch import nn
from torchrl.modules import LSTM as CompilableLSTM
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_mtc.cpu_capabilities import cpu_has_native_bf16


def use_compilable_lstms(module: nn.Module) -> int:
    """Replaces every ``nn.LSTM`` inside ``module`` by TorchRL's ``LSTM`` with the same weights.

    ``torch.compile`` breaks the graph at each ``nn.LSTM`` (its fused kernel cannot be traced);
    ``torchrl.modules.LSTM`` computes the same function (same ``state_dict``, outputs equal to
    float rounding) in traceable operations. Returns the number of LSTMs replaced.
    """
    replaced = 0
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if type(child) is nn.LSTM:
                if child.num_layers != 1 or child.bidirectional or child.proj_size or not child.batch_first:
                    raise ValueError(f"cannot replace {child}: only one-layer, batch-first, unidirectional LSTMs.")
                weight = child.weight_ih_l0
                twin = CompilableLSTM(
                    child.input_size,
                    child.hidden_size,
                    batch_first=True,
                    bias=child.bias,
                    device=weight.device,
                    dtype=weight.dtype,
                )
                twin.load_state_dict(child.state_dict())
                setattr(parent, name, twin)
                replaced += 1
    return replaced


def _uses_bf16(loss: LossModule, autocast: torch.dtype | None) -> bool:
    return autocast == torch.bfloat16 or getattr(loss, "precision", None) == "bf16"


class UpdateStep:
    """Computes the loss on a batch, backpropagates the sum of its ``loss_*`` keys and steps every optimizer.

    The target network moves every ``target_update_interval`` calls (``SoftUpdate``, outside
    the compiled region: a Python counter decides); with ``target_update=None`` the caller moves
    it (``recipes/mtc_sac.py`` does, on the run's own update count). ``compile=True`` compiles the whole step,
    forward, backward and optimizer steps, with ``torch.compile(mode=compile_mode)``, as TorchRL's
    SOTA SAC recipe does, after swapping the loss's LSTMs for traceable ones
    (:func:`use_compilable_lstms`); ``cudagraphs=True`` (CUDA only) also captures it in a CUDA
    graph (tensordict's ``CudaGraphModule``; the optimizers must be ``capturable``). ``autocast``
    runs the loss's forward under ``torch.autocast`` with that dtype, for losses without a
    precision setting of their own (TorchRL's ``SACLoss``; ``MTCLoss(precision="bf16")`` keeps
    its densities in fp32 itself).

    On a CPU it warns about the two settings measured to slow an update down there:
    ``compile=True`` (compiled MTC and SAC updates were slower than eager ones on the CPUs this
    project runs on; compile and CUDA graphs pay on a GPU) and bfloat16 on a CPU without hardware
    bfloat16 (:func:`cpu_has_native_bf16`), where it is emulated.

    Call it with a sampled batch; it returns the loss output, detached. ``calls`` counts the
    updates (set it when resuming, so that the target cadence continues).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc import MTCLoss, make_mtc_networks
        >>> nets = make_mtc_networks(3, Bounded(-1.0, 1.0, shape=(1,)), actor_hidden=(8,), critic_hidden=(8,))
        >>> loss = MTCLoss(nets.encoder, nets.policy, nets.qvalue, nets.dynamics_predictor,
        ...                nets.action_predictor, history_length=2)
        >>> optimizers = {k: torch.optim.Adam(p, 1e-3) for k, p in loss.parameter_groups().items() if p}
        >>> step = UpdateStep(loss, optimizers, SoftUpdate(loss, tau=0.01), target_update_interval=2)
        >>> batch = TensorDict({"observation": torch.randn(4, 2, 3), "action": torch.zeros(4, 2, 1),
        ...     "next": {"observation": torch.randn(4, 2, 3), "reward": torch.zeros(4, 2, 1),
        ...              "done": torch.zeros(4, 2, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(4, 2, 1, dtype=torch.bool)}}, [4, 2])
        >>> out = step(batch)
        >>> step.calls, out["loss_qvalue"].requires_grad
        (1, False)
    """

    def __init__(
        self,
        loss: LossModule,
        optimizers: Mapping[str, torch.optim.Optimizer],
        target_update: SoftUpdate | None,
        target_update_interval: int = 1,
        *,
        compile: bool = False,
        compile_mode: str | None = None,
        cudagraphs: bool = False,
        autocast: torch.dtype | None = None,
    ) -> None:
        if target_update_interval < 1:
            raise ValueError(f"target_update_interval must be >= 1, got {target_update_interval!r}.")
        if cudagraphs and not torch.cuda.is_available():
            raise ValueError("cudagraphs=True needs CUDA, which this machine does not have.")
        self.loss = loss
        self.optimizers = dict(optimizers)
        self.target_update = target_update
        self.target_update_interval = target_update_interval
        self.loss_keys = [key for key in loss.out_keys if key.startswith("loss_")]
        self.autocast = autocast
        self.device_type = next(loss.parameters()).device.type
        if self.device_type == "cpu":
            self._warn_slow_cpu_settings(compile, _uses_bf16(loss, autocast))
        self.calls = 0
        step = self._step
        if compile:
            use_compilable_lstms(loss)
            step = torch.compile(step, mode=compile_mode)
        if cudagraphs:
            step = CudaGraphModule(step, in_keys=[], out_keys=[], warmup=5)
        self._compiled_step = step

    @staticmethod
    def _warn_slow_cpu_settings(compile: bool, bf16: bool) -> None:
        if compile:
            warnings.warn(
                "compile=True on a CPU: the compiled update measured slower than the eager one "
                "(MTC, K = 8: 1.9x slower in bf16 on an AMX CPU, 1.3x in fp32 on an AVX512 one; "
                "SAC: 1.2-1.3x) after a warm-up of about two minutes; see the README's speed "
                "section. torch.compile and CUDA graphs are GPU features here.",
                stacklevel=3,
            )
        if bf16 and not cpu_has_native_bf16():
            warnings.warn(
                "bfloat16 on a CPU without AMX or AVX512-BF16 is emulated: an MTC update (K = 8, "
                "256 x 2) measured 2.6x (AVX512) to 3.8x (AVX2) slower than in float32 on such CPUs; "
                "use precision=fp32.",
                stacklevel=3,
            )

    def _step(self, batch: TensorDictBase) -> TensorDictBase:
        autocast = contextlib.nullcontext() if self.autocast is None else torch.autocast(self.device_type, self.autocast)
        with autocast:
            out = self.loss(batch)
        sum(out[key] for key in self.loss_keys).backward()
        for optimizer in self.optimizers.values():
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        return out.detach()

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        out = self._compiled_step(batch)
        self.calls += 1
        if self.target_update is not None and self.calls % self.target_update_interval == 0:
            self.target_update.step()
        return out
