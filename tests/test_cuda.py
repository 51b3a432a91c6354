"""CUDA-only checks (skipped on a machine without CUDA): ``benchmarks/gpu_check.py`` runs them."""

import copy

import pytest
import torch
from torch import nn
from torchrl.objectives import SoftUpdate

from tests._comparisons import assert_same_losses, assert_same_parameters
from tests._factories import slice_batch, small_loss
from tests.test_recipe import check_run_folder, run_recipe
from torchrl_mtc.modules.predictors import HistoryGaussianPredictor
from torchrl_mtc.training import UpdateStep, make_optimizers

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA"),
]


def _update(loss, **kwargs):
    capturable = kwargs.get("cudagraphs", False)
    optimizers = make_optimizers(loss.parameter_groups(), 1e-3, capturable=capturable)
    return UpdateStep(loss, optimizers, SoftUpdate(loss, tau=0.5), 2, **kwargs)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_a_cuda_update_trains_every_parameter_on_the_gpu(precision):
    loss = small_loss(precision=precision).cuda()
    step = _update(loss)
    before = {name: p.detach().clone() for name, p in loss.named_parameters()}
    for seed in range(3):
        out = step(slice_batch(seed=seed).cuda())
    for key in step.loss_keys:
        assert out[key].device.type == "cuda" and torch.isfinite(out[key]).all(), key
    for name, param in loss.named_parameters():
        assert not torch.equal(before[name], param), name
    for optimizer in step.optimizers.values():
        assert optimizer.param_groups[0]["fused"] is True
        for state in optimizer.state.values():
            assert state["exp_avg"].device.type == "cuda"


def test_cuda_graphs_replay_the_eager_update():
    eager_loss = small_loss().cuda()
    graphed_loss = copy.deepcopy(eager_loss)
    eager, graphed = _update(eager_loss), _update(graphed_loss, cudagraphs=True)
    # Eight steps, past CudaGraphModule's warm-up, so that the last calls replay the graph.
    assert_same_losses(eager, graphed, seeds=range(8), rtol=1e-3, atol=1e-4, device="cuda")
    assert_same_parameters(eager_loss, graphed_loss, atol=8 * 2e-3)


@pytest.mark.parametrize("extra", [[], ["precision=bf16", "algo.trained_positions=2"], ["cudagraphs=true"]])
def test_the_recipe_trains_on_cuda(tmp_path, extra):
    run_dir = tmp_path / "run"
    run_recipe(
        run_dir, "device=cuda", "replay.pin_memory=true", "collector.total_frames=400",
        "eval.interval_frames=200", "checkpoint.interval_frames=200", *extra,
    )
    check_run_folder(run_dir, frames=400, history=1)


def test_under_bf16_autocast_the_predictor_lstm_runs_in_fp32_not_fp16():
    # autocast's cuDNN RNN wrapper would cast to float16, whatever autocast's dtype
    predictor = HistoryGaussianPredictor(8, 4, lstm_hidden=16, mlp_hidden=(16,)).cuda()
    dtypes = []
    predictor.lstm.register_forward_hook(lambda module, inputs, output: dtypes.append(output[0].dtype))
    with torch.autocast("cuda", dtype=torch.bfloat16):
        loc, scale = predictor(torch.randn(5, 3, 8, device="cuda"))
    assert isinstance(predictor.lstm, nn.LSTM) and dtypes == [torch.float32]
    assert torch.isfinite(loc).all() and torch.isfinite(scale).all()
