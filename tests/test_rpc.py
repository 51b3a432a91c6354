"""RPCLoss (RPC-Orig, Eysenbach et al. 2021) and its networks, on tiny sizes."""

import doctest
import math

import pytest
import torch
from tensordict import TensorDict
from torch.distributions import Independent, Normal, kl_divergence
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SoftUpdate
from torchrl.objectives.utils import ValueEstimators

from torchrl_mtc.modules import rpc as rpc_networks
from torchrl_mtc.modules.rpc import (
    RPCEncoder,
    RPCNormalHead,
    RPCPredictor,
    make_rpc_actor,
    make_rpc_networks,
    normal_kl,
    squash_to_range,
)
from torchrl_mtc.objectives import rpc as rpc_loss
from torchrl_mtc.objectives.rpc import RPCLoss

OBSERVATION_DIM, ACTION_DIM, LATENT_DIM, BATCH = 5, 2, 3, 8
SPEC = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))


def _networks(seed: int = 0):
    torch.manual_seed(seed)
    return make_rpc_networks(
        OBSERVATION_DIM,
        SPEC,
        LATENT_DIM,
        encoder_hidden=(16,),
        predictor_hidden=(16, 16),
        critic_hidden=(16,),
    )


def _loss(seed: int = 0, **kwargs) -> RPCLoss:
    nets = _networks(seed)
    return RPCLoss(nets.encoder, nets.predictor, nets.policy, nets.qvalue, **kwargs)


def _batch(time: int | None = None, *, terminated: bool = False, seed: int = 1) -> TensorDict:
    generator = torch.Generator().manual_seed(seed)
    shape = [BATCH] if time is None else [BATCH, time]

    def randn(*size):
        return torch.randn(*shape, *size, generator=generator)

    flags = torch.full((*shape, 1), terminated)
    return TensorDict(
        {
            "observation": randn(OBSERVATION_DIM),
            "action": torch.rand(*shape, ACTION_DIM, generator=generator) * 2 - 1,
            "next": {
                "observation": randn(OBSERVATION_DIM),
                "reward": randn(1),
                "done": flags.clone(),
                "terminated": flags.clone(),
            },
        },
        shape,
    )


def _forward(loss: RPCLoss, batch: TensorDict, seed: int = 3) -> TensorDict:
    torch.manual_seed(seed)
    return loss(batch)


# ------------------------------------------------------------------------- distributions
def test_normal_kl_equals_torch_kl_divergence():
    generator = torch.Generator().manual_seed(0)
    loc_p, loc_q = torch.randn(2, 4, 3, generator=generator)
    scale_p, scale_q = torch.rand(2, 4, 3, generator=generator) + 0.1
    expected = kl_divergence(
        Independent(Normal(loc_p, scale_p), 1), Independent(Normal(loc_q, scale_q), 1)
    )
    torch.testing.assert_close(normal_kl(loc_p, scale_p, loc_q, scale_q), expected)


def test_normal_kl_is_zero_when_the_prior_equals_the_encoder():
    encoder = RPCEncoder(OBSERVATION_DIM, LATENT_DIM, (16,))
    loc, scale = encoder.distribution_params(torch.randn(BATCH, OBSERVATION_DIM))
    assert torch.equal(normal_kl(loc, scale, loc, scale), torch.zeros(BATCH))


def test_normal_head_bounds_and_centre():
    head = RPCNormalHead(mean_bound=30.0, min_scale=0.1, max_scale=10.0)
    features = torch.tensor([[-1e4, 0.0, 1e4, -1e4, 0.0, 1e4]])
    loc, scale = head(features)
    torch.testing.assert_close(loc, torch.tensor([[-30.0, 0.0, 30.0]]))
    torch.testing.assert_close(scale, torch.tensor([[0.1, math.log(2.0), 10.0]]))
    x = torch.zeros(2, requires_grad=True)
    squash_to_range(x, -2.0, 5.0).sum().backward()
    torch.testing.assert_close(x.grad, torch.ones(2))


def test_residual_predictor_predicts_z_t_at_initialisation():
    for predictor in (RPCPredictor(LATENT_DIM, ACTION_DIM, (16, 16)), _networks().predictor):
        z = torch.randn(BATCH, LATENT_DIM)
        loc, scale = predictor.distribution_params(z, torch.rand(BATCH, ACTION_DIM))
        assert torch.equal(loc, z)
        torch.testing.assert_close(scale, torch.full_like(scale, math.log(2.0)))
        td = predictor(TensorDict({"z": z, "action": torch.zeros(BATCH, ACTION_DIM)}, [BATCH]))
        assert torch.equal(td["prior_loc"], z)


def test_collection_actor_shares_encoder_and_policy():
    nets = _networks()
    shared = {id(p) for m in (nets.encoder, nets.policy) for p in m.parameters()}
    assert {id(p) for p in nets.actor.parameters()} == shared
    observation = TensorDict({"observation": torch.randn(BATCH, OBSERVATION_DIM)}, [BATCH])
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(mode):
            action = nets.actor(observation.clone())["action"]
        assert action.shape == (BATCH, ACTION_DIM) and bool((action.abs() <= 1).all())


# ---------------------------------------------------------------------------------- loss
def test_output_keys_finite_and_seeded_deterministic():
    loss = _loss()
    out = _forward(loss, _batch())
    again = _forward(_loss(), _batch())
    assert list(out.keys()) == [*loss.loss_keys, "kl", "entropy", "lambda", "alpha"]
    assert set(out.keys()) == set(loss.out_keys)
    for key in out.keys():
        assert torch.isfinite(out[key]).all(), key
        assert torch.equal(out[key], again[key]), key
        assert out[key].requires_grad == key.startswith("loss_"), key
    assert out["kl"] >= 0
    assert out["lambda"] == pytest.approx(1e-6) and out["alpha"] == pytest.approx(1.0)
    assert loss.target_entropy.item() == -ACTION_DIM / 2


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_reductions_agree_with_none(reduction):
    per_sample = _forward(_loss(reduction="none"), _batch())
    reduced = _forward(_loss(reduction=reduction), _batch())
    for key in per_sample.keys():
        assert per_sample[key].shape == (BATCH,), key
    for key in RPCLoss.loss_keys:
        expected = getattr(per_sample[key], reduction)()
        torch.testing.assert_close(reduced[key], expected)
    for key in ("kl", "entropy", "lambda", "alpha"):
        torch.testing.assert_close(reduced[key], per_sample[key].mean())


def test_slices_of_one_step_equal_flat_transitions():
    loss = _loss()
    flat, sliced = _batch(), _batch(time=1)
    sliced.set(("collector", "mask"), torch.ones(BATCH, 1, dtype=torch.bool))
    out_flat, out_sliced = _forward(loss, flat), _forward(loss, sliced)
    for key in out_flat.keys():
        assert torch.equal(out_flat[key], out_sliced[key]), key


def test_bad_batches_raise():
    loss = _loss()
    with pytest.raises(ValueError, match=r"batch_size=\[8, 3\]"):
        loss(_batch(time=3))
    with pytest.raises(ValueError, match="missing the keys"):
        loss(_batch().exclude(("next", "terminated")))


def test_each_loss_key_trains_exactly_its_group():
    loss = _loss()
    groups = loss.parameter_groups()
    assert set(groups) == set(RPCLoss.loss_keys)
    grouped = [id(p) for params in groups.values() for p in params]
    assert sorted(grouped) == sorted(id(p) for p in loss.parameters())
    out = _forward(loss, _batch())
    nets_parts = {"encoder": loss.encoder, "predictor": loss.predictor, "policy": loss.policy}
    for key, params in groups.items():
        for p in loss.parameters():
            p.grad = None
        out[key].backward(retain_graph=True)
        moved = {id(p) for p in loss.parameters() if p.grad is not None and p.grad.abs().sum() > 0}
        assert moved and moved <= {id(p) for p in params}, key
    for name, module in nets_parts.items():
        for p in loss.parameters():
            p.grad = None
        out["loss_actor"].backward(retain_graph=True)
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters()), name


def test_encoder_learns_through_the_next_observation_only():
    loss = _loss()
    batch = _batch()
    observation = batch["observation"].requires_grad_()
    next_observation = batch["next", "observation"].requires_grad_()
    out = _forward(loss, batch)
    out["loss_actor"].backward()
    assert observation.grad is None or not observation.grad.any()
    assert next_observation.grad.abs().sum() > 0


def test_td_target_on_terminal_transitions():
    loss = _loss(reduction="none", lambda_init=0.5, reward_scale=0.1)
    batch = _batch(terminated=True)
    out = _forward(loss, batch)
    reward = batch["next", "reward"].squeeze(-1)
    target = 0.1 * (reward - 0.5 * out["kl"])
    q_values = []
    for params in loss.qvalue_network_params.unbind(0):
        with params.to_module(loss.qvalue_network):
            critic_input = batch.select("observation", "action").clone()
            q_values.append(loss.qvalue_network(critic_input)["state_action_value"].squeeze(-1))
    expected = 0.5 * sum((q - target).pow(2) for q in q_values)
    torch.testing.assert_close(out["loss_qvalue"], expected.detach())


def test_dual_moves_lambda_towards_the_budget_and_stays_clipped():
    above = _loss(kl_constraint=0.0, lambda_init=1.0, max_lambda=2.0)
    below = _loss(kl_constraint=1e3, lambda_init=1.0, min_lambda=0.5)
    for loss, direction, bound in ((above, 1.0, 2.0), (below, -1.0, 0.5)):
        optimizer = torch.optim.Adam([loss.log_lambda], lr=0.1)
        out = _forward(loss, _batch())
        out["loss_lambda"].backward()
        torch.testing.assert_close(loss.log_lambda.grad, -(out["kl"].detach() - loss.kl_constraint))
        optimizer.step()
        assert (loss.kl_lambda.item() - 1.0) * direction > 0
        for _ in range(20):
            optimizer.zero_grad()
            _forward(loss, _batch())["loss_lambda"].backward()
            optimizer.step()
        assert loss.kl_lambda.item() == pytest.approx(bound)
        out = _forward(loss, _batch())
        assert out["lambda"].item() == pytest.approx(bound)
        assert loss.log_lambda.item() == pytest.approx(math.log(bound))


def test_soft_update_moves_the_target_critic():
    loss = _loss()
    updater = SoftUpdate(loss, tau=0.005)
    before = loss.target_qvalue_network_params.clone()
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(1.0)
    updater.step()
    online = loss.qvalue_network_params.detach()
    expected = before.apply(lambda t, s: 0.995 * t + 0.005 * s, online)
    for key, value in expected.items(True, True):
        torch.testing.assert_close(loss.target_qvalue_network_params[key], value)


def test_value_estimator_is_td0_with_a_settable_discount():
    loss = _loss().make_value_estimator(gamma=0.5)
    assert loss.value_estimator.gamma.item() == 0.5
    with pytest.raises(ValueError, match="TD1"):
        loss.make_value_estimator(ValueEstimators.TD1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kl_constraint": -1.0}, "-1.0"),
        ({"lambda_init": 1e-7}, "1e-07"),
        ({"max_lambda": 1e-7}, "1e-07"),
        ({"alpha_init": 0.0}, "0.0"),
        ({"reward_scale": 0.0}, "0.0"),
        ({"loss_function": "huber"}, "huber"),
        ({"num_qvalue_nets": 0}, "got 0"),
        ({"reduction": "avg"}, "avg"),
    ],
)
def test_bad_arguments_name_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        _loss(**kwargs)


def test_bad_scale_bounds_name_the_values():
    with pytest.raises(ValueError, match="min_scale=1.0"):
        RPCNormalHead(min_scale=1.0)


@pytest.mark.parametrize("module", [rpc_networks, rpc_loss], ids=["networks", "loss"])
def test_docstring_examples_run(module):
    torch.manual_seed(0)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_the_actor_alone_loads_the_weights_of_the_full_networks():
    networks = make_rpc_networks(OBSERVATION_DIM, SPEC, LATENT_DIM)
    actor = make_rpc_actor(OBSERVATION_DIM, SPEC, LATENT_DIM)
    actor.load_state_dict(networks.actor.state_dict())
    observation = TensorDict({"observation": torch.randn(BATCH, OBSERVATION_DIM)}, [BATCH])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(actor(observation.clone())["action"], networks.actor(observation.clone())["action"])
