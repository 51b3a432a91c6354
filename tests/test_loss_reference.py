"""``MTCLoss`` against MTC's objective recomputed from the paper's equations (``eq:LB``,
``eq:information-regularized reward``, ``appendix: Q loss``, ``eq:actor loss``, ``eq:dual obj 1``)
in plain torch: the networks' own layers, one trained transition at a time, none of the loss's
or the bound module's helpers. alpha > 0, m > 0, K > 1 trained steps per slice and rows padded
so short that some slots are not trained; values and the gradient of every key on every
parameter, in float64, within 1e-6 relative."""

from __future__ import annotations

import math

import torch
from torch.func import functional_call

from tests._factories import slice_batch, small_loss, small_networks, with_real_steps

ALPHA, BETA, M, K, H = 0.3, 0.2, 0.4, 3, 4
LENGTHS = [6, 6, 5, 3, 2, 1]  # T = H + K - 1 = 6; the last two rows leave slots untrained
KEYS = ("loss_qvalue", "loss_actor", "loss_predictor", "loss_tc_alpha", "loss_entropy")


def _frozen(module, *args):
    """``module(*args)`` with its parameters detached: the gradient reaches the inputs only."""
    return functional_call(module, {name: p.detach() for name, p in module.named_parameters()}, args)


def _gaussian(x, loc, scale):
    return torch.distributions.Normal(loc, scale).log_prob(x).sum(-1)


def _encoder(encoder, observation):
    """f_theta(z | s): the MLP's mean and clamped log-std."""
    loc, raw = encoder.net(observation).chunk(2, -1)
    return loc, raw.clamp(encoder.log_std_min, encoder.log_std_max).exp()


def _predictor(module, inputs, frozen):
    """The Gaussian after the last step of the ``[t + 1, d]`` history ``inputs``."""
    net = module.predictor
    run = _frozen if frozen else (lambda layer, *args: layer(*args))
    hidden = run(net.lstm, inputs.unsqueeze(0))[0][0, -1]
    loc, raw = run(net.norm, run(net.head, hidden)).chunk(2, -1)
    return loc, raw.clamp(net.log_std_min, net.log_std_max).exp()


def _tanh_policy(policy, z, noise):
    """A reparameterised tanh-Gaussian action on (-1, 1) and its log-density."""
    loc, scale = policy.module[0].module(z)
    u = loc + scale * noise
    log_det = 2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))
    return torch.tanh(u), (torch.distributions.Normal(loc, scale).log_prob(u) - log_det).sum(-1)


def _q(loss, params, observation, action):
    """``[Q_i(s, a)]`` of each critic's ``params``."""
    values = []
    for index in range(params.batch_size[0]):
        with params[index].to_module(loss.qvalue_network):
            inputs = {"observation": observation, "action": action}
            values.append(loss.qvalue_network.module(**inputs).squeeze(-1))
    return torch.stack(values)


def _reference(loss, batch, eps_z, eps_a):
    """Every key per trained (row, slot), ``{key: [values]}``, and which slots are trained."""
    enc, policy, q_eta, q_chi = loss.encoder, loss.policy, loss.dynamics_predictor, loss.action_predictor
    alpha, beta, gamma = loss.log_tc_alpha.exp(), loss.log_beta.exp(), loss.gamma
    obs, act = batch["observation"], batch["action"]
    out = {key: [] for key in (*KEYS, "bound", "q_target")}
    trained = torch.zeros(len(LENGTHS), K, dtype=torch.bool)
    for b, length in enumerate(LENGTHS):
        steps = [max(length - K + k, 0) for k in range(K)]
        loc, scale = _encoder(enc, torch.cat([obs[b], batch["next", "observation"][b, steps]]))
        z = loc + scale * eps_z[b]
        for k, t in enumerate(steps):
            if length - K + k < 0:
                continue
            trained[b, k] = True
            slot = obs.shape[1] + k  # z_{t+1} follows the slice's T latents
            z_next, s_next = z[slot], batch["next", "observation"][b, t]
            log_f = _gaussian(z_next, loc[slot], scale[slot])
            action, log_pi = _tanh_policy(policy, z[t], eps_a[0, b, k])
            next_action, next_log_pi = _tanh_policy(policy, z_next, eps_a[1, b, k])
            previous = torch.cat([torch.zeros_like(act[b, :1]), act[b, :t]])
            # eq:LB, for the reward and the dual (stopped), and with frozen predictors for the actor
            c_z = _gaussian(z_next, *_predictor(q_eta, torch.cat([z[: t + 1], act[b, : t + 1]], -1), True)) - log_f
            c_a = _gaussian(action, *_predictor(q_chi, torch.cat([z[: t + 1], previous], -1), True)) - log_pi
            bound = (1 - M) * c_z + M * c_a
            # the predictors' likelihood of the (stopped) latent and action
            log_q_eta = _gaussian(
                z_next.detach(), *_predictor(q_eta, torch.cat([z[: t + 1].detach(), act[b, : t + 1]], -1), False)
            )
            log_q_chi = _gaussian(
                action.detach(), *_predictor(q_chi, torch.cat([z[: t + 1].detach(), previous], -1), False)
            )
            not_done = 1.0 - batch["next", "terminated"][b, t].double().squeeze(-1)
            reward = batch["next", "reward"][b, t].squeeze(-1)
            with torch.no_grad():  # eq:information-regularized reward in the soft Bellman target
                next_q = _q(loss, loss.target_qvalue_network_params, s_next, next_action)
                target = reward + alpha * bound + gamma * not_done * (next_q - beta * next_log_pi).min()
            q = _q(loss, loss.qvalue_network_params, obs[b, t], act[b, t])
            frozen_q = _q(loss, loss.qvalue_network_params.detach(), s_next, next_action).min()
            actor = -beta.detach() * log_pi + alpha.detach() * bound + gamma * not_done * (
                frozen_q - beta.detach() * next_log_pi
            )
            values = {
                "loss_qvalue": ((q - target) ** 2).sum(),
                "loss_actor": -actor,
                "loss_predictor": -(log_q_eta + log_q_chi),
                "loss_tc_alpha": alpha * (bound.detach() - loss.target_bound),
                "loss_entropy": -loss.log_beta * (log_pi.detach() + loss.target_entropy),
                "bound": bound.detach(),
                "q_target": target,
            }
            for key, value in values.items():
                out[key].append(value)
    return {key: torch.stack(values) for key, values in out.items()}, trained


def _close(actual, expected, what):
    scale = expected.abs().max().clamp_min(1e-12)
    difference = ((actual - expected).abs().max() / scale).item()
    assert difference <= 1e-6, f"{what}: relative difference {difference:.2e}"


def _loss_outputs_and_reference(fused_predictor_pass: bool):
    loss = small_loss(
        small_networks(seed=3), history_length=H, trained_positions=K, alpha_init=ALPHA, entropy_init=BETA,
        bound_weight=M, fused_predictor_pass=fused_predictor_pass, reduction="none",
    ).double()
    batch = with_real_steps(slice_batch(batch=len(LENGTHS), steps=H + K - 1, seed=2, terminated_fraction=0.3),
                            torch.tensor(LENGTHS)).apply(lambda x: x.double() if x.is_floating_point() else x)
    torch.manual_seed(5)
    out = loss(batch.clone())
    torch.manual_seed(5)  # the loss's draws: the encoder's noise, then the policy's at s_t and s_{t+1}
    eps_z = torch.randn(len(LENGTHS), H + 2 * K - 1, loss.encoder.latent_dim, dtype=torch.float64)
    eps_a = torch.randn(2, len(LENGTHS), K, 2, dtype=torch.float64)
    expected, trained = _reference(loss, batch, eps_z, eps_a)
    assert torch.equal(loss.trained_mask(batch), trained) and not trained.all()
    return loss, out, expected, trained


def _assert_same_gradients(loss, got_loss, want_loss, what):
    parameters = dict(loss.named_parameters())
    got = torch.autograd.grad(got_loss, list(parameters.values()), retain_graph=True, allow_unused=True)
    want = torch.autograd.grad(want_loss, list(parameters.values()), retain_graph=True, allow_unused=True)
    for name, a, e in zip(parameters, got, want, strict=True):
        a = torch.zeros_like(parameters[name]) if a is None else a
        e = torch.zeros_like(parameters[name]) if e is None else e
        if e.abs().max() == 0:
            assert a.abs().max() == 0, f"d {what} / d {name} should be zero"
        else:
            _close(a, e, f"d {what} / d {name}")


def test_mtc_loss_is_the_papers_objective():
    loss, out, expected, trained = _loss_outputs_and_reference(fused_predictor_pass=False)
    for key in (*KEYS, "bound", "q_target"):
        _close(out[key][trained], expected[key], key)
        assert (out[key][~trained] == 0).all(), key
    for key in KEYS:
        _assert_same_gradients(loss, out[key].sum() / trained.sum(), expected[key].mean(), key)


def test_the_fused_predictor_pass_has_the_objectives_total_gradient():
    loss, out, expected, trained = _loss_outputs_and_reference(fused_predictor_pass=True)
    for key in KEYS:
        _close(out[key][trained], expected[key], key)
    total = sum(out[key].sum() for key in KEYS) / trained.sum()
    _assert_same_gradients(loss, total, sum(expected[key].mean() for key in KEYS), "the sum of the keys")
