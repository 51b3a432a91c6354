"""bfloat16 on every CPU: the probes, and the history predictors' LSTM on either answer."""

import pytest
import torch

from torchrl_mtc.cpu_capabilities import cpu_lstm_supports_bf16
from torchrl_mtc.modules import HistoryGaussianPredictor, predictors


class _Stop(Exception):
    """Raised by a forward pre-hook once it has seen what the LSTM would have run on."""


def _lstm_call(predictor: HistoryGaussianPredictor, inputs: torch.Tensor) -> tuple[torch.dtype, bool]:
    """(input dtype, autocast enabled) of the LSTM call, without running the LSTM kernel itself."""
    seen = []

    def record(module, args):
        seen.append((args[0].dtype, torch.is_autocast_enabled("cpu")))
        raise _Stop

    handle = predictor.lstm.register_forward_pre_hook(record)
    try:
        with pytest.raises(_Stop), torch.autocast("cpu", dtype=torch.bfloat16):
            predictor(inputs)
    finally:
        handle.remove()
    return seen[0]


def test_the_lstm_probe_tells_what_a_predictor_sized_lstm_does_under_bf16_autocast():
    lstm = torch.nn.LSTM(30, 256, batch_first=True)  # walker's latent and the paper's hidden size
    inputs = torch.randn(32, 9, 30)
    if cpu_lstm_supports_bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out, _ = lstm(inputs)
        assert out.dtype == torch.bfloat16
    else:
        with pytest.raises(RuntimeError), torch.autocast("cpu", dtype=torch.bfloat16):
            lstm(inputs)


def test_without_a_bf16_lstm_the_predictor_runs_its_lstm_in_fp32_and_the_rest_in_bf16(monkeypatch):
    monkeypatch.setattr(predictors, "cpu_lstm_supports_bf16", lambda: False)
    predictor = HistoryGaussianPredictor(5, 3, lstm_hidden=16, mlp_hidden=(16,))
    inputs = torch.randn(4, 6, 5)
    assert _lstm_call(predictor, inputs) == (torch.float32, False)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loc, scale = predictor(inputs, index=torch.full((4,), 5))
    assert loc.shape == (4, 3) and loc.dtype == torch.bfloat16 and torch.isfinite(scale).all()
    fp32_hidden, _ = predictor.lstm(inputs)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert torch.equal(predictor._lstm_outputs(inputs), fp32_hidden)


def test_with_a_bf16_lstm_the_predictor_leaves_it_to_autocast(monkeypatch):
    monkeypatch.setattr(predictors, "cpu_lstm_supports_bf16", lambda: True)
    predictor = HistoryGaussianPredictor(5, 3, lstm_hidden=16, mlp_hidden=(16,))
    assert _lstm_call(predictor, torch.randn(4, 6, 5)) == (torch.float32, True)


def test_outside_autocast_the_probe_is_not_consulted(monkeypatch):
    def fail():
        raise AssertionError("the probe was consulted in a float32 forward")

    monkeypatch.setattr(predictors, "cpu_lstm_supports_bf16", fail)
    predictor = HistoryGaussianPredictor(5, 3, lstm_hidden=16, mlp_hidden=(16,))
    loc, _ = predictor(torch.randn(4, 6, 5))
    assert loc.dtype == torch.float32
