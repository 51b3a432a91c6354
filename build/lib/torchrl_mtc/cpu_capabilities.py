"""What this process's CPU and its oneDNN build can do in bfloat16, asked once per process.

Both answers come from the machine itself, never from a list of CPU names:

* :func:`cpu_has_native_bf16`: bfloat16 matrix products in hardware (AMX tiles or AVX512-BF16).
  Elsewhere oneDNN emulates them, and ``precision="bf16"`` is slower than float32.
* :func:`cpu_lstm_supports_bf16`: whether torch's fused LSTM kernel runs under bfloat16 autocast.
  oneDNN has no bfloat16 LSTM primitive for a CPU without AVX512 (an AVX2-only CPU raises
  "could not create a primitive descriptor for the LSTM forward propagation primitive"), so
  :class:`~torchrl_mtc.modules.HistoryGaussianPredictor` runs its LSTM in float32 there.
"""

from __future__ import annotations

import functools

import torch
from torch import nn


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (AMX tiles or AVX512-BF16)."""
    # private probes of torch.cpu (torch >= 2.3); a torch without them is taken to have neither
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, probe, lambda: False)() for probe in probes)


@functools.cache
def cpu_lstm_supports_bf16() -> bool:
    """Whether ``nn.LSTM`` runs forward and backward under CPU bfloat16 autocast in this process.

    One step of a one-unit LSTM answers it (well under a millisecond); the answer is kept.
    """
    lstm = nn.LSTM(1, 1, batch_first=True)
    try:
        with torch.enable_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            out, _ = lstm(torch.zeros(1, 1, 1))
        out.float().sum().backward()
    except RuntimeError:
        return False
    return True
