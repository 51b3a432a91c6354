"""LZ-SAC and SPAC (Saanum et al., NeurIPS 2023) on plain SAC networks."""

from __future__ import annotations

import lz4.frame
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate
from torchrl.objectives.sac import compute_rsample_log_prob

from torchrl_mtc.modules import NetworkSpec, make_critic, make_policy
from torchrl_mtc.objectives import (
    PRESETS,
    MTCLoss,
    loss_parameter_groups,
    make_loss,
    preset_networks,
)
from torchrl_mtc.objectives.lz_sac import LZSACLoss
from torchrl_mtc.objectives.sequence_priors import (
    ActionSequenceTransformer,
    lz4_compression_bonus,
)
from torchrl_mtc.objectives.spac import SPACLoss
from torchrl_mtc.training import make_optimizers

OBS_DIM, ACTION_DIM, H = 5, 2, 10
KINDS = ("lz_sac", "spac")


def _spec() -> Bounded:
    return Bounded(-1.0, 1.0, shape=(ACTION_DIM,))


def _prior(dropout: float = 0.1) -> ActionSequenceTransformer:
    return ActionSequenceTransformer(
        ACTION_DIM, embedding_dim=8, num_heads=2, hidden_dim=16, max_length=H - 1, dropout=dropout
    )


def _loss(kind: str, seed: int = 0, **kwargs) -> LZSACLoss | SPACLoss:
    torch.manual_seed(seed)
    actor = make_policy(OBS_DIM, _spec(), (16, 16), z_key="observation")
    critic = make_critic(OBS_DIM, ACTION_DIM, (16, 16))
    if kind == "lz_sac":
        loss = LZSACLoss(actor, critic, history_length=H, **kwargs)
    else:
        dropout = kwargs.pop("dropout", 0.1)
        loss = SPACLoss(
            actor, critic, _prior(dropout), history_length=H, min_chunk_length=2, **kwargs
        )
    return loss.make_value_estimator(gamma=0.9)


def _batch(batch: int = 12, seed: int = 0, empty_row: bool = False) -> TensorDict:
    """[batch, H] right-padded slices; row 0 has one real step, row 1 is full."""
    g = torch.Generator().manual_seed(seed)
    real = torch.randint(1, H + 1, (batch, 1), generator=g)
    real[0], real[1] = 1, H
    if empty_row:
        real[2] = 0
    return TensorDict(
        {
            "observation": torch.randn(batch, H, OBS_DIM, generator=g),
            "action": torch.rand(batch, H, ACTION_DIM, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(batch, H, OBS_DIM, generator=g),
                "reward": torch.randn(batch, H, 1, generator=g),
                "done": torch.zeros(batch, H, 1, dtype=torch.bool),
                "terminated": torch.rand(batch, H, 1, generator=g) < 0.2,
            },
            "collector": {"mask": torch.arange(H) < real},
        },
        [batch, H],
    )


def _reference_encoding_cost(action_sequence, next_action, quantization_res=100):
    """``LZSAC.get_encoding_cost`` of ``models/sac.py`` (simple_priors), transcribed."""
    next_action = (next_action * quantization_res).floor().detach().cpu().numpy()
    action_sequence = (action_sequence * quantization_res).floor().detach().cpu().numpy()
    scores = torch.zeros(len(action_sequence))
    for i, seq in enumerate(action_sequence):
        seq = seq.ravel()
        length_t = len(lz4.frame.compress(seq))
        new_sequence = np.concatenate((seq, next_action[i]), axis=0)
        length_t2 = len(lz4.frame.compress(new_sequence))
        scores[i] = length_t - length_t2
    return scores


# ---------------------------------------------------------------------------- the LZ4 bonus
def test_lz4_bonus_prefers_a_constant_sequence_to_a_random_one():
    g = torch.Generator().manual_seed(0)
    constant = torch.full((1, 40, 6), 0.37)
    random = torch.rand(1, 40, 6, generator=g) * 2 - 1
    length = torch.tensor([40])
    repeat = lz4_compression_bonus(constant, length, constant[:, 0])
    noise = lz4_compression_bonus(random, length, torch.rand(1, 6, generator=g) * 2 - 1)
    assert repeat.item() > noise.item()
    # the same comparison computed with lz4.frame alone, as the reference does
    assert _reference_encoding_cost(constant, constant[:, 0]) > _reference_encoding_cost(
        random, torch.rand(1, 6, generator=g) * 2 - 1
    )


def test_lz4_bonus_equals_the_reference_computation_row_by_row():
    g = torch.Generator().manual_seed(3)
    history = torch.rand(6, 12, 3, generator=g) * 2 - 1
    history[1] = 0.25  # a compressible row
    history[2, :, 0] = torch.linspace(-1, 1, 12)
    action = torch.rand(6, 3, generator=g) * 2 - 1
    action[1] = 0.25
    lengths = torch.tensor([12, 12, 7, 3, 1, 0])
    bonus = lz4_compression_bonus(history, lengths, action)
    reference = torch.stack(
        [
            _reference_encoding_cost(history[row : row + 1, :n], action[row : row + 1])[0]
            for row, n in enumerate(lengths.tolist())
        ]
    )
    torch.testing.assert_close(bonus, reference, rtol=0, atol=0)
    assert bonus[1] > bonus[0]


# ------------------------------------------------------------------------- the exact losses
def _manual_terms(loss, batch, seed, generator_seed):
    """Every input of the losses recomputed without the loss's helpers, with the same draws."""
    chunk = int(torch.randint(loss.min_chunk_length, H, (1,), generator=_gen(generator_seed)))
    rows = batch.shape[0]
    last = batch["collector", "mask"].long().sum(-1) - 1
    actions = batch["action"]
    transition = batch[torch.arange(rows), last]
    critic_histories = [
        actions[b, max(0, t - chunk + 1) : t + 1] for b, t in enumerate(last.tolist())
    ]
    actor_histories = [actions[b, max(0, t - chunk + 1) : t] for b, t in enumerate(last.tolist())]
    torch.manual_seed(seed)
    observations = torch.stack(
        [transition.select("observation"), transition["next"].select("observation")]
    )
    with loss.actor_network_params.to_module(loss.actor_network):
        sampled, log_prob = compute_rsample_log_prob(loss.actor_network.get_dist(observations))
    return chunk, transition, critic_histories, actor_histories, sampled, log_prob


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _critic(loss, params, observation, action):
    values = []
    for i in range(loss.num_qvalue_nets):
        with params[i].to_module(loss.qvalue_network):
            td = TensorDict({"observation": observation, "action": action}, observation.shape[:1])
            values.append(loss.qvalue_network(td)["state_action_value"].squeeze(-1))
    return torch.stack(values)


def _check_sac_terms(loss, out, transition, sampled, log_prob, next_score, fresh_score):
    alpha = loss.alpha
    (fresh, next_action), (fresh_lp, next_lp) = sampled.unbind(0), log_prob.unbind(0)
    with torch.no_grad():
        next_q = _critic(
            loss, loss.target_qvalue_network_params, transition["next", "observation"], next_action
        )
        not_terminated = (~transition["next", "terminated"].squeeze(-1)).float()
        target = transition["next", "reward"].squeeze(-1) + 0.9 * not_terminated * (
            next_q.min(0).values - alpha * (next_lp - next_score)
        )
        q = _critic(
            loss, loss.qvalue_network_params, transition["observation"], transition["action"]
        )
        q_fresh = _critic(loss, loss.qvalue_network_params, transition["observation"], fresh)
    torch.testing.assert_close(out["loss_qvalue"], (q - target).pow(2).sum(0))
    torch.testing.assert_close(
        out["loss_actor"], alpha * (fresh_lp - fresh_score) - q_fresh.min(0).values
    )
    torch.testing.assert_close(
        out["loss_alpha"], -loss.log_alpha * (fresh_lp + loss.target_entropy), check_dtype=False
    )


def test_lz_sac_losses_equal_the_reference_math_on_masked_slices():
    loss = _loss("lz_sac", reduction="none", generator=_gen(7))
    batch = _batch()
    torch.manual_seed(11)
    out = loss(batch)
    chunk, transition, critic_h, actor_h, sampled, log_prob = _manual_terms(loss, batch, 11, 7)
    assert out["chunk_length"][0] == chunk
    assert len(actor_h[0]) == 0 and len(critic_h[1]) == chunk  # a 1-step row and a full row
    fresh, next_action = sampled.unbind(0)
    next_bonus = torch.stack(
        [
            _reference_encoding_cost(h[None], a[None])[0]
            for h, a in zip(critic_h, next_action, strict=True)
        ]
    )
    fresh_bonus = torch.stack(
        [_reference_encoding_cost(h[None], a[None])[0] for h, a in zip(actor_h, fresh, strict=True)]
    )
    torch.testing.assert_close(out["lz_bonus"], fresh_bonus)
    _check_sac_terms(loss, out, transition, sampled, log_prob, next_bonus, fresh_bonus)


def _reference_log_prior(prior, history, action):
    """log p(action | history), one row: the transformer on that history alone."""
    if len(history) == 0:
        loc, scale = prior.initial_loc, prior.initial_log_std.exp()
    else:
        locs, scales = prior(history[None])
        loc, scale = locs[0, -1], scales[0, -1]
    pre_tanh = torch.atanh(action)
    normal = torch.distributions.Normal(loc, scale).log_prob(pre_tanh)
    return (normal - torch.log1p(-action.pow(2))).sum(-1)


def test_spac_losses_equal_the_reference_math_on_masked_slices():
    loss = _loss("spac", reduction="none", generator=_gen(5), dropout=0.0)
    batch = _batch()
    torch.manual_seed(13)
    out = loss(batch)
    chunk, transition, critic_h, actor_h, sampled, log_prob = _manual_terms(loss, batch, 13, 5)
    assert out["chunk_length"][0] == chunk
    fresh, next_action = sampled.unbind(0)
    with torch.no_grad():
        next_prior = torch.stack(
            [
                _reference_log_prior(loss.prior, h, a)
                for h, a in zip(critic_h, next_action, strict=True)
            ]
        )
        fresh_prior = torch.stack(
            [_reference_log_prior(loss.prior, h, a) for h, a in zip(actor_h, fresh, strict=True)]
        )
    torch.testing.assert_close(out["prior_log_prob"], fresh_prior, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out["loss_prior"], -fresh_prior, rtol=1e-4, atol=1e-4)
    _check_sac_terms(loss, out, transition, sampled, log_prob, next_prior, fresh_prior)


# ------------------------------------------------------------------------ the SPAC prior
def test_spac_prior_log_density_of_a_repeated_action_rises_when_fitted():
    loss = _loss("spac")
    repeated = torch.tensor([0.3, -0.5])
    head = loss.actor_network.module[0].module[0][-1]  # the policy's last linear layer
    with torch.no_grad():  # a policy that always plays ``repeated``
        head.weight.zero_()
        head.bias.copy_(torch.cat([torch.atanh(repeated), torch.full((ACTION_DIM,), -6.0)]))
    batch = _batch(batch=16)
    batch["action"] = repeated.expand_as(batch["action"]).clone()
    optimizer = torch.optim.Adam(loss.parameter_groups()["loss_prior"], lr=3e-3)
    log_probs = []
    for _ in range(40):
        out = loss(batch)
        optimizer.zero_grad()
        out["loss_prior"].backward()
        optimizer.step()
        log_probs.append(out["prior_log_prob"].item())
    assert log_probs[-1] > log_probs[0] + 1.0, log_probs


def test_spac_actor_gradient_goes_through_the_prior():
    grads = []
    for prior_seed in (1, 2):
        loss = _loss("spac", dropout=0.0)
        torch.manual_seed(prior_seed)
        loss.prior = _prior(dropout=0.0)
        torch.manual_seed(0)
        out = loss(_batch())
        params = loss.parameter_groups()["loss_actor"]
        grads.append(torch.autograd.grad(out["loss_actor"], params))
    assert any(not torch.allclose(a, b) for a, b in zip(*grads, strict=True))


# ------------------------------------------------------------------------- shared invariants
@pytest.mark.parametrize("kind", KINDS)
def test_each_loss_key_moves_exactly_its_parameter_group(kind):
    loss = _loss(kind)
    groups = loss.parameter_groups()
    assert set(groups) == set(loss.loss_keys)
    every = [id(p) for params in groups.values() for p in params]
    assert sorted(every) == sorted(id(p) for p in loss.parameters())
    for key in loss.loss_keys:
        loss.zero_grad(set_to_none=True)
        torch.manual_seed(0)
        loss(_batch())[key].backward()
        for group, params in groups.items():
            moved = [p.grad is not None and bool(p.grad.abs().sum() > 0) for p in params]
            assert any(moved) if group == key else not any(moved), (key, group)


@pytest.mark.parametrize("kind", KINDS)
def test_losses_are_finite_and_seeded_deterministic(kind):
    outs = []
    for seed in (0, 0, 1):
        loss = _loss(kind)
        torch.manual_seed(seed)
        outs.append(loss(_batch(empty_row=True)))
    assert all(torch.isfinite(value).all() for value in outs[0].values())
    for key in outs[0].keys():
        torch.testing.assert_close(outs[0][key], outs[1][key], rtol=0, atol=0)
    assert any(not torch.equal(outs[0][key], outs[2][key]) for key in outs[0].keys())


@pytest.mark.parametrize("kind", KINDS)
def test_generator_seeds_the_chunk_lengths_in_their_range(kind):
    lengths = []
    for _ in range(2):
        loss = _loss(kind, generator=_gen(4))
        lengths.append([loss.draw_chunk_length() for _ in range(200)])
    assert lengths[0] == lengths[1]
    assert set(lengths[0]) == set(range(loss.min_chunk_length, H))


@pytest.mark.parametrize("kind", KINDS)
def test_reductions_agree_over_the_trained_rows(kind):
    batch = _batch(empty_row=True)
    outs = {}
    for reduction in ("none", "mean", "sum"):
        loss = (
            _loss(kind, reduction=reduction, dropout=0.0)
            if kind == "spac"
            else _loss(kind, reduction=reduction)
        )
        torch.manual_seed(0)
        outs[reduction] = loss(batch)
    trained = loss.trained_mask(batch)
    assert outs["none"].shape == (batch.shape[0],) and not trained[2] and trained.sum() == 11
    for key in loss.loss_keys:
        per_row = outs["none"][key]
        assert per_row[2] == 0
        torch.testing.assert_close(outs["mean"][key], per_row[trained].mean())
        torch.testing.assert_close(outs["sum"][key], per_row.sum())
    torch.testing.assert_close(outs["mean"]["entropy"], outs["none"]["entropy"][trained].mean())
    assert set(outs["mean"].keys()) == set(loss.out_keys)


@pytest.mark.parametrize("kind", KINDS)
def test_the_target_critic_sets_the_target_and_soft_update_moves_it(kind):
    loss = _loss(kind, dropout=0.0) if kind == "spac" else _loss(kind)
    updater = SoftUpdate(loss, tau=0.25)  # copies the critics into the targets
    batch = _batch()
    torch.manual_seed(0)
    before = loss(batch)
    loss.target_qvalue_network_params.apply_(lambda p: p.data.add_(0.5))
    torch.manual_seed(0)
    after = loss(batch)
    assert not torch.allclose(before["loss_qvalue"], after["loss_qvalue"])
    torch.testing.assert_close(before["loss_actor"], after["loss_actor"])
    target = loss.target_qvalue_network_params.clone()
    online = loss.qvalue_network_params.clone()
    updater.step()
    for new, old, source in zip(
        loss.target_qvalue_network_params.values(True, True),
        target.values(True, True),
        online.values(True, True),
        strict=True,
    ):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * source)


def test_fixed_alpha_is_a_buffer_that_no_loss_trains():
    loss = _loss("lz_sac", fixed_alpha=True)
    assert loss.parameter_groups()["loss_alpha"] == []
    assert "log_alpha" in dict(loss.named_buffers())
    torch.testing.assert_close(loss.alpha, torch.tensor(0.1))


def _preset_networks(preset: str):
    """Small networks of the kind ``preset`` trains (pixels for CURL and SAC-AE)."""
    torch.manual_seed(0)
    pixels = PRESETS[preset].observation == "pixels"
    spec = NetworkSpec(
        "pixels" if pixels else "observation",
        (9, 32, 32) if pixels else (OBS_DIM,),
        latent_dim=4,
        encoder_hidden=(8,),
        actor_hidden=(8,),
        critic_hidden=(8,),
        predictor_lstm_hidden=8,
        predictor_mlp_hidden=(8,),
        pixel_trunk={"feature_dim": 8, "num_filters": 4},
        **preset_networks(preset, 1e-6),
    )
    return spec.build(_spec())


@pytest.mark.parametrize("preset", sorted(name for name, row in PRESETS.items() if not row.learned_alpha))
def test_every_preset_that_can_fix_alpha_keeps_it_untrained(preset):
    networks = _preset_networks(preset)
    initial = {key: value for key, value in {"alpha_init": 0.3, "entropy_init": 0.2}.items()
               if key in PRESETS[preset].accepts}
    learned = make_loss(preset, networks, fixed_alpha=False, **initial)
    fixed = make_loss(preset, networks, fixed_alpha=True, **initial)
    # MTC's alpha is its total-correlation multiplier (alpha_init); the SAC losses' the temperature
    key, value = ("loss_tc_alpha", 0.3) if isinstance(fixed, MTCLoss) else ("loss_alpha", 0.2)
    assert len(loss_parameter_groups(learned)[key]) == 1
    assert loss_parameter_groups(fixed)[key] == []
    assert key not in make_optimizers(loss_parameter_groups(fixed), 1e-3)
    alpha = fixed.alpha if isinstance(fixed, MTCLoss) else fixed.log_alpha.exp()
    torch.testing.assert_close(alpha, torch.tensor(value))
    assert not any(p.requires_grad for name, p in fixed.named_buffers() if "alpha" in name)


@pytest.mark.parametrize("preset", [name for name, row in PRESETS.items() if row.learned_alpha])
def test_a_preset_that_learns_its_temperature_refuses_fixed_alpha(preset):
    networks = _preset_networks(preset)
    assert len(loss_parameter_groups(make_loss(preset, networks, fixed_alpha=False))["loss_alpha"]) == 1
    with pytest.raises(ValueError, match=f"fixed_alpha=True is not allowed: fixed_alpha must be false: preset '{preset}' learns its temperature"):
        make_loss(preset, networks, fixed_alpha=True)


def test_state_dict_round_trip_reproduces_spac_outputs():
    source, copy = _loss("spac", seed=0), _loss("spac", seed=1)
    copy.load_state_dict(source.state_dict())
    batch = _batch()
    outs = []
    for loss in (source, copy):
        torch.manual_seed(0)
        outs.append(loss(batch))
    for key in outs[0].keys():
        torch.testing.assert_close(outs[0][key], outs[1][key])


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: _loss("lz_sac", min_chunk_length=H), "min_chunk_length"),
        (lambda: _loss("lz_sac", resolution=0.0), "resolution"),
        (lambda: _loss("lz_sac", reduction="avg"), "reduction"),
        (lambda: ActionSequenceTransformer(2, embedding_dim=10, num_heads=6), "divide"),
        (
            lambda: SPACLoss(
                make_policy(OBS_DIM, _spec(), (8,), z_key="observation"),
                make_critic(OBS_DIM, ACTION_DIM, (8,)),
                _prior(),
                history_length=H + 1,
            ),
            "max_length",
        ),
    ],
)
def test_bad_arguments_are_named(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_a_batch_of_the_wrong_length_is_named():
    with pytest.raises(ValueError, match="history_length = 10"):
        _loss("lz_sac")(_batch()[:, :4])
