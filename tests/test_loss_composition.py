"""MTC's regulariser in TorchRL's own losses: ``docs/composition.md`` runs as written, the public
bound is ``MTCLoss``'s, and with alpha fixed at 0 the composed ``SACLoss`` is TorchRL's."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import torch
from torchrl.objectives import SACLoss

from tests._factories import slice_batch, small_loss, small_networks, with_real_steps
from torchrl_mtc.objectives import TotalCorrelationBound, TotalCorrelationDual, regularized_loss
from torchrl_mtc.objectives._common import trained_steps

PAGE = Path(__file__).resolve().parents[1] / "docs" / "composition.md"


@pytest.mark.slow
def test_the_composition_page_trains_sac_td3_and_crossq():
    namespace = {"__name__": "composition"}
    for block in re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S):
        exec(compile(block, str(PAGE), "exec"), namespace)
    for name in ("sac", "td3", "crossq"):
        out, bounds = namespace[f"{name}_out"], namespace[f"{name}_bounds"]
        assert len(bounds) == 300 and all(math.isfinite(b) for b in bounds), name
        assert all(torch.isfinite(value).all() for key, value in out.items() if key.startswith("loss_")), name
        first, last = sum(bounds[:20]) / 20, sum(bounds[-20:]) / 20  # I_p = 0
        assert abs(last) < 0.5 * abs(first), f"{name}: bound {first:.2f} -> {last:.2f}"


def _bound(networks, **kwargs):
    return TotalCorrelationBound(
        networks.encoder, networks.dynamics_predictor, networks.action_predictor, networks.policy, **kwargs
    )


@pytest.mark.parametrize("trained_positions", [1, 3])
def test_the_public_bound_is_mtc_losss(trained_positions):
    networks = small_networks()
    loss = small_loss(networks, alpha_init=0.2, bound_weight=0.4, trained_positions=trained_positions, reduction="none")
    batch = with_real_steps(slice_batch(steps=loss.slice_length), torch.arange(16) % loss.slice_length + 1)
    bound = _bound(networks, bound_weight=0.4)
    torch.manual_seed(0)
    expected = loss(batch.clone())
    steps, trained = trained_steps(batch, trained_positions)
    torch.manual_seed(0)
    got = bound(batch.clone(), steps, loss.alpha)
    for key, value in (("bound", got.value), ("bound_state", got.state), ("bound_action", got.action)):
        value = torch.where(trained, value, 0.0).reshape(expected[key].shape)
        assert torch.equal(value, expected[key]), key
    assert torch.equal(torch.where(trained, got.predictor_loss, 0.0).reshape(expected["loss_predictor"].shape),
                       expected["loss_predictor"])


def test_with_alpha_fixed_at_zero_the_composed_sac_loss_is_sacs():
    networks = small_networks()
    sac = SACLoss(networks.actor, networks.qvalue)
    bound = _bound(networks, bound_weight=0.5)
    dual = TotalCorrelationDual(alpha_init=0.0, fixed_alpha=True)
    batch = with_real_steps(slice_batch(steps=4, terminated_fraction=0.3), torch.arange(16) % 4 + 1)
    torch.manual_seed(0)
    out = regularized_loss(sac, bound, dual, batch.clone())
    steps, _ = trained_steps(batch)
    torch.manual_seed(0)
    bound(batch.clone(), steps, dual.alpha)  # the composition draws the bound's samples first
    expected = sac(batch[torch.arange(16).unsqueeze(-1), steps].squeeze(1))
    assert set(expected.keys()) < set(out.keys())
    for key, value in expected.items():
        assert torch.equal(out[key], value), key
    assert torch.isfinite(out["bound"]) and out["loss_tc_alpha"] == 0


def test_the_composed_loss_trains_every_network_of_sac_and_the_bound():
    networks = small_networks()
    sac = SACLoss(networks.actor, networks.qvalue)
    bound = _bound(networks, bound_weight=0.5)
    dual = TotalCorrelationDual(alpha_init=0.1, target_bound=0.0)
    out = regularized_loss(sac, bound, dual, slice_batch(steps=4))
    sum(value for key, value in out.items() if key.startswith("loss_")).backward()
    for module in (sac, bound, dual):
        for name, parameter in module.named_parameters():
            assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name
    # d loss_tc_alpha / d log alpha = alpha (C - I_p), I_p = 0
    torch.testing.assert_close(dual.log_alpha.grad, dual.alpha * out["bound"])
