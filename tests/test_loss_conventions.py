"""The slice losses (``MTCLoss``, ``RPCLoss``, ``LZSACLoss``, ``SPACLoss``) behave like TorchRL
losses where a TorchRL user composes them: checks in the style of TorchRL's
``test/objectives/test_sac.py``, on the golden cases' weights and batches."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import ValueEstimators
from torchrl.objectives.value import TD0Estimator, TDLambdaEstimator

from tests._factories import OBS_DIM, action_spec, slice_batch, small_loss, small_networks
from tests.golden import GOLDEN_PATH, build_case
from torchrl_mtc.modules import make_mtc_networks
from torchrl_mtc.objectives import make_loss

GOLDEN = torch.load(GOLDEN_PATH, weights_only=True)
SLICE_LOSSES = ["mtc", "rpc_orig", "lz_sac", "spac"]


def _loss_and_batch(name: str):
    _, _, loss, _ = build_case(name)
    loss.load_state_dict(GOLDEN["cases"][name]["state_dict"])
    case = GOLDEN["cases"][name]
    return loss, TensorDict(case["batch"], batch_size=case["batch_size"])


def _critic_loss(loss, batch) -> torch.Tensor:
    torch.manual_seed(1)
    with torch.no_grad():
        return loss(batch.clone())["loss_qvalue"]


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_the_target_is_the_value_estimators(name):
    loss, batch = _loss_and_batch(name)
    gamma = float(loss.value_estimator.gamma)
    reference = _critic_loss(loss, batch)
    loss.make_value_estimator(TD0Estimator(gamma=0.5, value_network=None))
    assert not torch.equal(_critic_loss(loss, batch), reference)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    assert torch.equal(_critic_loss(loss, batch), reference)


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_the_discount_survives_a_state_dict_round_trip(name):
    loss, batch = _loss_and_batch(name)
    loss.make_value_estimator(gamma=0.5)
    expected = _critic_loss(loss, batch)
    _, _, fresh, _ = build_case(name)
    fresh.load_state_dict(loss.state_dict())
    assert float(fresh.value_estimator.gamma) == 0.5
    assert torch.equal(_critic_loss(fresh, batch), expected)


def test_mtc_constructor_discount_is_the_estimators_and_reloads():
    loss = small_loss(gamma=0.9)
    assert float(loss.value_estimator.gamma) == pytest.approx(0.9)
    fresh = small_loss()  # gamma 0.99
    fresh.load_state_dict(loss.state_dict())
    assert fresh.gamma == pytest.approx(0.9)
    with pytest.raises(ValueError, match=r"gamma must lie in \[0, 1\], got 1.5"):
        small_loss(gamma=1.5)


def test_an_mtc_state_saved_without_an_estimator_keeps_the_constructor_discount():
    state = {k: v for k, v in small_loss(gamma=0.9).state_dict().items() if not k.startswith("_value_estimator.")}
    loss = small_loss(gamma=0.95)
    loss.load_state_dict(state)
    assert loss.gamma == pytest.approx(0.95)


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_make_value_estimator_takes_td0_as_enum_class_or_instance(name):
    loss, _ = _loss_and_batch(name)
    assert loss.make_value_estimator(TD0Estimator, gamma=0.7) is loss
    assert type(loss.value_estimator) is TD0Estimator and float(loss.value_estimator.gamma) == pytest.approx(0.7)
    estimator = TD0Estimator(gamma=0.6, value_network=None)
    loss.make_value_estimator(estimator)
    assert loss.value_estimator is estimator
    assert estimator.tensor_keys.reward == loss.tensor_keys.reward
    for other in (ValueEstimators.TDLambda, TDLambdaEstimator):
        with pytest.raises(ValueError, match="TD0"):
            loss.make_value_estimator(other, gamma=0.9, lmbda=0.9)


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_reset_parameters_recursive_resets_every_network(name):
    loss, _ = _loss_and_batch(name)
    before = {key: value.clone() for key, value in loss.state_dict().items()}
    loss.reset_parameters_recursive()
    after = loss.state_dict()
    networks = {key.split(".")[0] for key in before if "." in key} - {"_value_estimator"}
    unchanged = sorted(
        network for network in networks
        if all(torch.equal(before[k], after[k]) for k in before if k.startswith(network + "."))
    )
    assert not unchanged, f"not reset: {unchanged}"


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_select_out_keys_keeps_those_entries(name):
    loss, batch = _loss_and_batch(name)
    every = list(loss.out_keys)
    assert loss.select_out_keys("loss_qvalue", "loss_actor") is loss
    assert loss.out_keys == ["loss_qvalue", "loss_actor"]
    assert set(loss(batch.clone()).keys()) == {"loss_qvalue", "loss_actor"}
    loss.reset_out_keys()
    assert loss.out_keys == every and set(loss(batch.clone()).keys()) == set(every)
    with pytest.raises(ValueError, match="cannot write \\['q_value_typo'\\]"):
        loss.out_keys = ["q_value_typo"]


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_reduction_none_reads_as_mean(name):
    loss, batch = _loss_and_batch(name)
    loss.reduction = None
    assert loss.reduction == "mean"
    assert loss(batch.clone())["loss_qvalue"].shape == ()
    with pytest.raises(ValueError, match="reduction must be one of \\('mean', 'sum', 'none'\\), got 'max'"):
        loss.reduction = "max"


@pytest.mark.parametrize("name", SLICE_LOSSES)
def test_torchrls_estimator_checks_hold(name):
    # TorchRL's loss tests: the class form with its value network, and keys renamed on the loss
    # reach the estimator (set_advantage_keys_through_loss_test)
    loss, _ = _loss_and_batch(name)
    loss.make_value_estimator(TD0Estimator, gamma=0.5, value_network=None)
    assert loss.gamma == pytest.approx(0.5)
    loss.set_keys(reward="reward2", done="done2", terminated="terminated2")
    keys = loss.value_estimator.tensor_keys
    assert (keys.reward, keys.done, keys.terminated) == ("reward2", "done2", "terminated2")


def test_the_actors_action_bounds_move_with_it():
    actor = small_networks().actor.double()
    bounds = actor.module[-1].distribution_kwargs
    assert bounds["low"].dtype == bounds["high"].dtype == torch.float64
    assert not any("low" in key or "high" in key for key in actor.state_dict())


def test_networks_and_loss_with_a_renamed_action_key():
    """``NetworkSpec(action_key=...)`` and ``set_keys(action=...)`` rename the action the actor
    writes, the critic reads and the loss takes; the loss then needs no ``("next", <action>)`` and
    gives the outputs of the default key on the same weights and batch."""
    sizes = {"latent_dim": 8, "encoder_hidden": (32,), "actor_hidden": (32,), "critic_hidden": (32,),
             "predictor_lstm_hidden": 16, "predictor_mlp_hidden": (16,)}
    losses = {}
    for key in ("action", "act"):
        torch.manual_seed(0)
        networks = make_mtc_networks(OBS_DIM, action_spec(), action_key=key, **sizes)
        losses[key] = make_loss("mtc", networks, history_length=4)
        losses[key].set_keys(action=key)
    assert "act" in losses["act"].in_keys and ("next", "act") not in losses["act"].in_keys
    batch = slice_batch(steps=losses["act"].slice_length)
    torch.manual_seed(1)
    expected = losses["action"](batch.clone())
    torch.manual_seed(1)
    renamed = losses["act"](batch.clone().rename_key_("action", "act"))
    for name in ("loss_qvalue", "loss_actor", "loss_predictor", "loss_entropy"):
        torch.testing.assert_close(renamed[name], expected[name], rtol=0, atol=0)
