import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests._factories import ACTION_DIM, LATENT_DIM, OBS_DIM, action_spec, small_networks
from torchrl_mtc.modules import (
    ActionPredictor,
    GaussianEncoder,
    HistoryGaussianPredictor,
    LatentDynamicsPredictor,
    make_mtc_networks,
)


@pytest.mark.parametrize("batch_shape", [(5,), (3, 4), (2, 3, 4)])
def test_encoder_any_leading_batch_dims(batch_shape):
    encoder = GaussianEncoder(OBS_DIM, latent_dim=7, hidden=(16,))
    with set_exploration_type(ExplorationType.RANDOM):
        td = encoder(TensorDict({"observation": torch.randn(*batch_shape, OBS_DIM)}, batch_shape))
    for key in ("z_loc", "z_scale", "z"):
        assert td[key].shape == (*batch_shape, 7)
    assert (td["z_scale"] >= torch.tensor(-10.0).exp()).all()
    assert (td["z_scale"] <= torch.tensor(2.0).exp()).all()
    assert not torch.equal(td["z"], td["z_loc"])


def test_encoder_deterministic_mode_returns_mean_and_samples_are_reparameterised():
    encoder = GaussianEncoder(OBS_DIM, latent_dim=4, hidden=(16,))
    obs = torch.randn(8, OBS_DIM)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        loc, _, z = encoder.encode(obs)
    assert torch.equal(z, loc)
    assert torch.equal(encoder.encode(obs)[2], loc)  # outside any context: deterministic, as TorchRL
    with set_exploration_type(ExplorationType.RANDOM):
        _, _, z = encoder.encode(obs)
    assert not torch.equal(z, loc)
    z.sum().backward()
    assert encoder.net[0].weight.grad is not None


def test_encoder_log_std_floor_holds_for_extreme_outputs():
    encoder = GaussianEncoder(OBS_DIM, latent_dim=4, hidden=(16,))
    with torch.no_grad():
        encoder.net[-1].bias[4:] = -1e4
    _, scale, _ = encoder.encode(torch.randn(3, OBS_DIM))
    assert torch.allclose(scale, torch.full_like(scale, torch.tensor(-10.0).exp()))


def test_encoder_custom_keys():
    encoder = GaussianEncoder(OBS_DIM, 4, (8,), in_keys=["obs"], out_keys=("m", "s", "latent"))
    td = encoder(TensorDict({"obs": torch.randn(2, OBS_DIM)}, [2]))
    assert set(td.keys()) == {"obs", "m", "s", "latent"}


@pytest.mark.parametrize("bad", [dict(latent_dim=0), dict(in_features=-1), dict(log_std_min=3.0)])
def test_encoder_bad_arguments(bad):
    kwargs = dict(in_features=OBS_DIM, latent_dim=4)
    kwargs.update(bad)
    with pytest.raises(ValueError, match=str(list(bad.values())[0])):
        GaussianEncoder(**kwargs)


def test_history_predictor_is_causal():
    predictor = HistoryGaussianPredictor(5, 3, lstm_hidden=8, mlp_hidden=(8,))
    inputs = torch.randn(4, 6, 5)
    loc, scale = predictor(inputs)
    changed = inputs.clone()
    changed[:, 3:] += 10.0
    loc_changed, _ = predictor(changed)
    assert torch.allclose(loc[:, :3], loc_changed[:, :3])
    assert not torch.allclose(loc[:, 3:], loc_changed[:, 3:])
    index = torch.tensor([0, 5, 2, 3])
    loc_at, scale_at = predictor(inputs, index)
    assert torch.allclose(loc_at, loc[torch.arange(4), index], atol=1e-6)
    assert torch.allclose(scale_at, scale[torch.arange(4), index], atol=1e-6)
    several = torch.tensor([[0, 5], [2, 3], [5, 5], [1, 4]])
    loc_at, scale_at = predictor(inputs, several)
    assert loc_at.shape == (4, 2, 3)
    rows = torch.arange(4).unsqueeze(-1)
    assert torch.allclose(loc_at, loc[rows, several], atol=1e-6)
    assert torch.allclose(scale_at, scale[rows, several], atol=1e-6)


@pytest.mark.parametrize(
    "predictor, first_step_seeing_a_2",
    [(ActionPredictor, 3), (LatentDynamicsPredictor, 2)],
    ids=["action predictor sees only previous actions", "dynamics predictor sees the current action"],
)
def test_predictor_reads_an_action_from_its_step_on(predictor, first_step_seeing_a_2):
    q = predictor(LATENT_DIM, ACTION_DIM, lstm_hidden=8, mlp_hidden=(8,))
    z, actions = torch.randn(3, 5, LATENT_DIM), torch.rand(3, 5, ACTION_DIM)
    loc, _ = q.predict(z, actions)
    changed = actions.clone()
    changed[:, 2] = -actions[:, 2]
    loc_changed, _ = q.predict(z, changed)
    step = first_step_seeing_a_2
    assert torch.allclose(loc[:, :step], loc_changed[:, :step])  # q_chi predicts a_2 without a_2
    assert not torch.allclose(loc[:, step], loc_changed[:, step])


def test_predictor_tensordict_forward_and_time_dimension_required():
    q_eta = LatentDynamicsPredictor(LATENT_DIM, ACTION_DIM, lstm_hidden=8, mlp_hidden=(8,))
    td = TensorDict({"z": torch.randn(2, 7, LATENT_DIM), "action": torch.rand(2, 7, ACTION_DIM)}, [2, 7])
    q_eta(td)
    assert td["next_z_pred_loc"].shape == (2, 7, LATENT_DIM)
    with pytest.raises(ValueError, match="time dimension"):
        q_eta(TensorDict({"z": torch.randn(LATENT_DIM), "action": torch.rand(ACTION_DIM)}, []))


def _fit(predictor, z, actions, steps=250):
    optimizer = torch.optim.Adam(predictor.parameters(), lr=3e-3)
    history = []
    for _ in range(steps):
        loc, scale = predictor.predict(z[:, :-1], actions[:, :-1])
        target = z[:, 1:]
        nll = (0.5 * ((target - loc) / scale).pow(2) + scale.log()).sum(-1).mean()
        optimizer.zero_grad()
        nll.backward()
        optimizer.step()
        history.append(nll.item())
    return history


def test_dynamics_predictor_nll_falls_on_predictable_latents():
    torch.manual_seed(0)
    steps, batch = 9, 64
    rotation = torch.linalg.qr(torch.randn(LATENT_DIM, LATENT_DIM))[0] * 0.95
    control = torch.randn(ACTION_DIM, LATENT_DIM) * 0.3
    actions = torch.rand(batch, steps, ACTION_DIM) * 2 - 1
    z = [torch.randn(batch, LATENT_DIM)]
    for k in range(steps - 1):
        z.append(z[-1] @ rotation + actions[:, k] @ control)
    predictable = torch.stack(z, 1)
    noise = torch.randn_like(predictable)

    torch.manual_seed(1)
    fit_predictable = _fit(LatentDynamicsPredictor(LATENT_DIM, ACTION_DIM, 32, (32, 32)), predictable, actions)
    torch.manual_seed(1)
    fit_noise = _fit(LatentDynamicsPredictor(LATENT_DIM, ACTION_DIM, 32, (32, 32)), noise, actions)
    assert fit_predictable[-1] < fit_predictable[0] - 3.0
    assert fit_predictable[-1] < fit_noise[-1] - 2.0


def test_make_mtc_networks_paper_sizes():
    nets = make_mtc_networks(24, action_spec())
    assert nets.encoder.latent_dim == 30
    assert nets.encoder.net[0].out_features == 256
    linear_sizes = [m.out_features for m in nets.policy.modules() if isinstance(m, torch.nn.Linear)]
    assert linear_sizes == [1024, 1024, 2 * ACTION_DIM]
    critic_sizes = [m.out_features for m in nets.qvalue.modules() if isinstance(m, torch.nn.Linear)]
    assert critic_sizes == [1024, 1024, 1]
    assert nets.dynamics_predictor.predictor.lstm.hidden_size == 256


def test_actor_shares_encoder_and_policy_and_is_deterministic_in_eval():
    nets = small_networks()
    actor_params = {id(p) for p in nets.actor.parameters()}
    assert actor_params == {id(p) for p in nets.encoder.parameters()} | {id(p) for p in nets.policy.parameters()}
    td = TensorDict({"observation": torch.randn(6, OBS_DIM)}, [6])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first = nets.actor(td.clone())
        second = nets.actor(td.clone())
    assert torch.equal(first["action"], second["action"])
    assert torch.allclose(first["action"], torch.tanh(first["loc"]))
    with set_exploration_type(ExplorationType.RANDOM):
        sampled = nets.actor(td.clone())["action"]
    assert (sampled.abs() <= 1).all() and not torch.equal(sampled, first["action"])


def test_policy_log_std_bounds():
    nets = small_networks()
    with torch.no_grad():
        nets.policy.module[0].module[0][-1].bias[ACTION_DIM:] = 1e3
    td = nets.policy(TensorDict({"z": torch.randn(4, LATENT_DIM)}, [4]))
    assert torch.allclose(td["scale"], torch.full_like(td["scale"], torch.tensor(2.0).exp()))


@pytest.mark.parametrize("shape", [(9,), (9, 84, 84)], ids=["state", "pixels"])
def test_network_spec_builds_plain_sac_and_its_actor_alone(shape):
    from torchrl_mtc.modules import GaussianEncoder, NetworkSpec
    from torchrl_mtc.objectives import loss_parameter_groups, make_loss

    key = "observation" if len(shape) == 1 else "pixels"
    spec = NetworkSpec(key, shape, actor_hidden=(16,), critic_hidden=(16,), architecture="sac",
                       dynamics_predictor=False, action_predictor=False)
    networks = spec.build(action_spec())
    assert networks.encoder is None and networks.policy is networks.actor
    assert not any(isinstance(m, GaussianEncoder) for m in networks.actor.modules())
    assert (networks.trunk is None) == (len(shape) == 1)
    alone = spec.build_actor(action_spec())
    assert alone.state_dict().keys() == networks.actor.state_dict().keys()
    groups = loss_parameter_groups(make_loss("sac", networks, action_spec=action_spec()))
    if networks.trunk is not None:
        trunk = {id(p) for p in networks.trunk.parameters()}
        assert trunk <= {id(p) for p in groups["loss_qvalue"]}
        assert not trunk & {id(p) for p in groups["loss_actor"]}
    observation = torch.zeros(3, *shape, dtype=torch.uint8 if key == "pixels" else torch.float32)
    out = networks.actor(TensorDict({key: observation}, [3]))
    assert out["action"].shape == (3, ACTION_DIM)


def test_plain_sac_has_no_history_predictors():
    from torchrl_mtc.modules import NetworkSpec

    with pytest.raises(ValueError, match="architecture='sac' needs dynamics_predictor=False"):
        NetworkSpec("observation", (9,), architecture="sac")
    with pytest.raises(ValueError, match="architecture='dreamer' is unknown"):
        NetworkSpec("observation", (9,), architecture="dreamer", dynamics_predictor=False)
