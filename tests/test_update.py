"""UpdateStep: one update of loss, optimizers and target, eager or compiled whole."""

import copy
import warnings

import pytest
import torch
from torchrl.objectives import SoftUpdate

import torchrl_mtc.training.update as update_module
from tests._comparisons import assert_same_losses, assert_same_parameters
from tests._factories import slice_batch, small_loss
from torchrl_mtc.training import UpdateStep, use_compilable_lstms


def _optimizers(loss):
    return {key: torch.optim.Adam(params, lr=1e-3) for key, params in loss.parameter_groups().items() if params}


def test_compilable_lstms_compute_the_same_predictions():
    loss = small_loss()
    twin = copy.deepcopy(loss)
    assert use_compilable_lstms(twin) == 2
    assert not any(type(m) is torch.nn.LSTM for m in twin.modules())
    assert_same_losses(loss, twin, seeds=[0], rtol=1e-4, atol=1e-5)


def test_the_target_moves_every_interval_and_every_group_steps():
    loss = small_loss()
    step = UpdateStep(loss, _optimizers(loss), SoftUpdate(loss, tau=0.5), target_update_interval=2)
    before = {name: p.detach().clone() for name, p in loss.named_parameters()}
    targets = [loss.target_qvalue_network_params.clone()]
    for _ in range(4):
        out = step(slice_batch())
        targets.append(loss.target_qvalue_network_params.clone())
    assert step.calls == 4 and not out["loss_actor"].requires_grad
    moved = [not (a == b).all() for a, b in zip(targets, targets[1:], strict=False)]
    assert moved == [False, True, False, True]
    assert all(not torch.equal(before[name], p) for name, p in loss.named_parameters() if p.requires_grad)
    assert all(p.grad is None for p in loss.parameters())


def test_cudagraphs_need_cuda():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    loss = small_loss()
    with pytest.raises(ValueError, match="cudagraphs=True needs CUDA"):
        UpdateStep(loss, _optimizers(loss), SoftUpdate(loss, tau=0.5), cudagraphs=True)


def test_compile_on_a_cpu_warns_that_it_is_slower():
    loss = small_loss()
    with pytest.warns(UserWarning, match="compile=True on a CPU: the compiled update measured slower"):
        UpdateStep(loss, _optimizers(loss), SoftUpdate(loss, tau=0.5), compile=True)


def _precision_warnings(loss, autocast=None):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        UpdateStep(loss, _optimizers(loss), SoftUpdate(loss, tau=0.5), autocast=autocast)
    return [w for w in caught if "bfloat16 on a CPU without AMX" in str(w.message)]


@pytest.mark.parametrize("native", [True, False])
def test_bf16_warns_exactly_where_the_cpu_emulates_it(monkeypatch, native):
    monkeypatch.setattr(update_module, "cpu_has_native_bf16", lambda: native)
    expected = 0 if native else 1
    assert len(_precision_warnings(small_loss(precision="bf16"))) == expected
    assert len(_precision_warnings(small_loss(), autocast=torch.bfloat16)) == expected
    assert _precision_warnings(small_loss()) == []


@pytest.mark.slow
def test_the_compiled_update_matches_the_eager_one(monkeypatch):
    # Inductor draws its own random numbers unless told to call torch's, as eager code does.
    monkeypatch.setattr(torch._inductor.config, "fallback_random", True)
    eager_loss = small_loss()
    compiled_loss = copy.deepcopy(eager_loss)
    use_compilable_lstms(eager_loss)  # the same arithmetic on both sides
    eager = UpdateStep(eager_loss, _optimizers(eager_loss), SoftUpdate(eager_loss, tau=0.5))
    compiled = UpdateStep(compiled_loss, _optimizers(compiled_loss), SoftUpdate(compiled_loss, tau=0.5), compile=True)
    assert_same_losses(eager, compiled, seeds=range(3), rtol=1e-3, atol=1e-4)
    # Adam moves a parameter by about lr per step whatever the gradient's size, so rounding-level
    # gradient differences near zero show up as up to 2 * lr per step.
    assert_same_parameters(eager_loss, compiled_loss, atol=3 * 2e-3)
