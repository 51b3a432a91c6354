import copy
import re

import pytest
import torch
from torchrl.data import Bounded
from torchrl.modules import ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import TD0Estimator

from tests._factories import (
    ACTION_DIM,
    slice_batch,
    small_loss,
    small_networks,
    with_real_steps,
)
from torchrl_mtc.modules import make_pixel_mtc_networks
from torchrl_mtc.objectives import (
    PRESETS,
    MTCLoss,
    loss_parameter_groups,
    make_loss,
    preset_value,
)

LOSS_KEYS = ("loss_qvalue", "loss_actor", "loss_predictor", "loss_tc_alpha", "loss_entropy")
# the number of trained positions per slice the invariants are checked at
TRAINED_POSITIONS = [1, 3]


def _nonzero_grad_params(loss, key_value):
    for p in loss.parameters():
        p.grad = None
    key_value.backward(retain_graph=True)
    return {id(p) for p in loss.parameters() if p.grad is not None and p.grad.abs().sum() > 0}


def _ids(params):
    return {id(p) for p in params}


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_output_keys_and_loss_keys(trained_positions):
    loss = small_loss(trained_positions=trained_positions)
    out = loss(slice_batch(steps=loss.slice_length))
    assert set(loss.out_keys) <= set(out.keys())
    assert tuple(loss.loss_keys) == LOSS_KEYS
    for key in loss.out_keys:
        assert torch.isfinite(out[key]).all(), key
    for key in out.keys():
        if not key.startswith("loss_"):
            assert not out[key].requires_grad, key


def _pin_log_stds(networks, raw_log_std: float) -> None:
    """Sets the encoder's and the policy's raw log-std outputs to ``raw_log_std`` for every input."""
    with torch.no_grad():
        encoder_out = networks.encoder.net[-1]
        encoder_out.weight[networks.encoder.latent_dim :] = 0.0
        encoder_out.bias[networks.encoder.latent_dim :] = raw_log_std
        policy_out = networks.policy.module[0].module[0][-1]
        policy_out.weight[ACTION_DIM:] = 0.0
        policy_out.bias[ACTION_DIM:] = raw_log_std


def _near_deterministic(networks):
    """Pins both stds at the floor (exp(-10)) so that sampled actions are the means up to ~1e-4."""
    _pin_log_stds(networks, -20.0)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_invariant_1_alpha_zero_critic_loss_equals_torchrl_sac(reduction, trained_positions):
    networks = small_networks(seed=3)
    _near_deterministic(networks)
    kwargs = dict(entropy_init=1e-6, gamma=0.97, loss_function="l2", reduction=reduction)
    mtc = small_loss(
        networks, alpha_init=0.0, fixed_alpha=True, trained_positions=trained_positions, **kwargs
    )
    sac = SACLoss(
        networks.actor,
        networks.qvalue,
        alpha_init=1e-6,
        loss_function="l2",
        reduction=reduction,
        scalar_output_mode="exclude" if reduction == "none" else None,
    )
    sac.make_value_estimator(ValueEstimators.TD0, gamma=0.97)
    sac.qvalue_network_params.data.copy_(mtc.qvalue_network_params.data)
    sac.target_qvalue_network_params.data.copy_(mtc.target_qvalue_network_params.data)
    # make the target critic differ from the online one, as after training
    mtc.target_qvalue_network_params.apply_(lambda p: p.data.mul_(0.9))
    sac.target_qvalue_network_params.apply_(lambda p: p.data.mul_(0.9))

    batch = slice_batch(batch=32, steps=mtc.slice_length, terminated_fraction=0.3)
    mtc_loss = mtc(batch.clone())["loss_qvalue"]
    # a full slice trains its last K steps: SAC on those transitions, row by row
    sac_loss = sac(batch[:, -trained_positions:].reshape(-1).clone())["loss_qvalue"]
    if reduction == "none":
        mtc_loss = mtc_loss.reshape(-1)
    assert mtc_loss.shape == sac_loss.shape
    assert torch.allclose(mtc_loss, sac_loss, rtol=1e-4, atol=1e-4), (mtc_loss, sac_loss)
    # the comparison can fail: a different discount changes the loss
    mtc.gamma = 0.5
    changed = mtc(batch.clone())["loss_qvalue"].reshape(sac_loss.shape)
    assert not torch.allclose(changed, sac_loss, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
@pytest.mark.parametrize("fused", [True, False])
def test_invariant_2_m_zero_sends_no_gradient_to_action_predictor(fused, trained_positions):
    networks = small_networks()
    kwargs = dict(alpha_init=0.5, trained_positions=trained_positions)
    loss = small_loss(networks, bound_weight=0.0, fused_predictor_pass=fused, **kwargs)
    batch = slice_batch(steps=loss.slice_length)
    out = loss(batch)
    moved = _nonzero_grad_params(loss, out["loss_actor"])
    assert not moved & _ids(networks.action_predictor.parameters())
    # with m > 0 the action bound does reach encoder and policy
    loss = small_loss(networks, bound_weight=0.5, fused_predictor_pass=False, **kwargs)
    out = loss(batch)
    assert not _nonzero_grad_params(loss, out["loss_actor"]) & _ids(
        networks.action_predictor.parameters()
    )


def test_rpc_preset_is_one_step_without_action_predictor():
    networks = small_networks()
    loss = make_loss("rpc", networks)
    assert loss.history_length == 1 and loss.bound_weight == 0.0 and loss.action_predictor is None
    out = loss(slice_batch(steps=1))
    assert torch.equal(out["bound"], out["bound_state"])
    with pytest.raises(ValueError, match=r"T = history_length \+ trained_positions - 1 = 1; got"):
        loss(slice_batch(steps=4))


def _backpropagate_every_loss(loss, batch, seed: int):
    """The outputs on a copy of ``batch`` (sampled after ``manual_seed(seed)``), the sum of
    every loss key backpropagated into fresh gradients."""
    torch.manual_seed(seed)
    out = loss(batch.clone())
    for p in loss.parameters():
        p.grad = None
    sum(out[key] for key in LOSS_KEYS).backward()
    return out


def _assert_same_outputs(loss, other, batch) -> None:
    """``loss`` and ``other`` write the same outputs, bit for bit, on a copy of ``batch`` each."""
    torch.manual_seed(0)
    expected = loss(batch.clone())
    torch.manual_seed(0)
    got = other(batch.clone())
    for key in expected.keys():
        assert torch.equal(expected[key], got[key]), key


def _loss_groups_and_outputs(trained_positions: int, fused: bool):
    """A loss with both bounds weighted, its parameter groups (as ids) and its outputs."""
    networks = small_networks()
    loss = small_loss(
        networks, alpha_init=0.3, bound_weight=0.4, fused_predictor_pass=fused, trained_positions=trained_positions
    )
    groups = {key: _ids(params) for key, params in loss.parameter_groups().items()}
    return networks, loss, groups, loss(slice_batch(steps=loss.slice_length))


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_invariant_3_each_key_moves_only_its_group_unfused(trained_positions):
    _, loss, groups, out = _loss_groups_and_outputs(trained_positions, fused=False)
    for key in LOSS_KEYS:
        moved = _nonzero_grad_params(loss, out[key])
        assert moved, f"{key} moves nothing"
        assert moved <= groups[key], f"{key} moves parameters outside its group"
        assert len(moved) == len(groups[key]), f"{key} leaves parameters of its group untouched"


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_invariant_3_fused_pass_routes_the_bound_through_loss_predictor(trained_positions):
    networks, loss, groups, out = _loss_groups_and_outputs(trained_positions, fused=True)
    for key in ("loss_qvalue", "loss_tc_alpha", "loss_entropy", "loss_actor"):
        assert _nonzero_grad_params(loss, out[key]) <= groups[key], key
    moved = _nonzero_grad_params(loss, out["loss_predictor"])
    assert groups["loss_predictor"] <= moved
    assert moved <= groups["loss_predictor"] | groups["loss_actor"]
    assert moved & _ids(networks.encoder.parameters())


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
@pytest.mark.parametrize("bound_weight", [0.0, 1e-6, 0.4])
def test_fused_and_unfused_passes_have_the_same_total_gradient(bound_weight, trained_positions):
    loss = small_loss(
        alpha_init=0.3, bound_weight=bound_weight, trained_positions=trained_positions
    )
    batch = slice_batch(steps=loss.slice_length)

    def total_gradient(fused):
        loss.total_correlation.fused_predictor_pass = fused
        out = _backpropagate_every_loss(loss, batch, seed=7)
        return out, [p.grad.clone() for p in loss.parameters()]

    out_fused, fused = total_gradient(True)
    out_unfused, unfused = total_gradient(False)
    for key in LOSS_KEYS:
        assert torch.allclose(out_fused[key], out_unfused[key])
    for a, b in zip(fused, unfused, strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
@pytest.mark.parametrize("target_bound, direction", [(1e3, 1.0), (-1e3, -1.0)])
def test_invariant_4_alpha_dual_moves_towards_the_target(
    target_bound, direction, trained_positions
):
    loss = small_loss(
        alpha_init=1e-3, target_bound=target_bound, trained_positions=trained_positions
    )
    optimizer = torch.optim.Adam([loss.log_tc_alpha], lr=1e-2)
    before = loss.alpha.item()
    for seed in range(5):
        out = loss(slice_batch(seed=seed, steps=loss.slice_length))
        assert (out["bound"].item() < target_bound) == (direction > 0)
        optimizer.zero_grad()
        out["loss_tc_alpha"].backward()
        optimizer.step()
    assert (loss.alpha.item() - before) * direction > 0


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_invariant_5_finite_deterministic_and_reductions_agree(trained_positions):
    loss = small_loss(alpha_init=0.1, bound_weight=0.2, trained_positions=trained_positions)
    batch = slice_batch(steps=loss.slice_length, terminated_fraction=0.2)
    shape = (16,) if trained_positions == 1 else (16, trained_positions)
    torch.manual_seed(11)
    first = loss(batch.clone())
    torch.manual_seed(11)
    second = loss(batch.clone())
    for key in first.keys():
        assert torch.isfinite(first[key]).all(), key
        assert torch.equal(first[key], second[key]), key
    torch.manual_seed(12)
    assert not torch.equal(loss(batch.clone())["loss_actor"], first["loss_actor"])

    per_sample = {}
    for reduction in ("none", "sum", "mean"):
        loss.reduction = reduction
        torch.manual_seed(11)
        per_sample[reduction] = loss(batch.clone())
    assert per_sample["none"].batch_size == shape
    for key in LOSS_KEYS:
        assert per_sample["none"][key].shape == shape
        assert torch.allclose(per_sample["none"][key].sum(), per_sample["sum"][key], rtol=1e-5)
        assert torch.allclose(per_sample["none"][key].mean(), per_sample["mean"][key], rtol=1e-5)
        assert torch.allclose(per_sample["mean"][key], first[key])


def test_masked_rows_train_their_last_real_step():
    loss = small_loss(alpha_init=0.2)
    batch = slice_batch(batch=8, steps=4)
    mask = torch.ones(8, 4, dtype=torch.bool)
    mask[:4, 2:] = False  # rows 0-3: two real steps, then padding
    batch.set(("collector", "mask"), mask)
    loss.reduction = "none"
    torch.manual_seed(0)
    out = loss(batch.clone())
    # changing the padded steps changes nothing for those rows
    corrupted = batch.clone()
    corrupted["observation"][:4, 2:] = 1e3
    corrupted["next", "reward"][:4, 2:] = 1e3
    torch.manual_seed(0)
    out_corrupted = loss(corrupted)
    for key in ("loss_qvalue", "loss_actor", "loss_predictor", "bound"):
        assert torch.allclose(out[key][:4], out_corrupted[key][:4]), key
    # and the trained transition is the last real one: its reward enters the target
    shifted = batch.clone()
    shifted["next", "reward"][:4, 1] += 5.0
    torch.manual_seed(0)
    assert torch.allclose(loss(shifted)["q_target"][:4], out["q_target"][:4] + 5.0, atol=1e-4)


def _noiseless(networks):
    """Lowers both std floors to exp(-30) and pins the stds there: samples are the means."""
    networks.encoder.log_std_min = -30.0
    networks.policy.module[0].module[1].log_std_min = -30.0
    _pin_log_stds(networks, -40.0)


def test_slices_have_history_length_plus_trained_positions_minus_one_steps():
    loss = small_loss(history_length=4, trained_positions=3)
    assert loss.slice_length == 6
    message = (
        "T = history_length + trained_positions - 1 = 6; got batch_size=[16, 4], whose time dimension is 4"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        loss(slice_batch(steps=4))
    with pytest.raises(ValueError, match=r"T = history_length \+ trained_positions - 1 = 6"):
        loss(slice_batch(steps=6)[:, -1])


def test_each_trained_position_reads_the_history_up_to_it():
    """Slot k of a row is the loss of one position trained on the row cut after its step."""
    networks = small_networks(seed=3)
    _noiseless(networks)
    # alpha = 0 and a tiny beta: what is left does not depend on the sampling noise
    kwargs = dict(
        alpha_init=0.0, fixed_alpha=True, entropy_init=1e-6, bound_weight=0.3, reduction="none"
    )
    loss = small_loss(networks, history_length=4, trained_positions=3, **kwargs)
    lengths = torch.tensor([6, 6, 5, 2, 1, 6])  # rows cut at an episode start have fewer
    batch = with_real_steps(slice_batch(batch=6, steps=6, terminated_fraction=0.3), lengths)
    out = loss(batch.clone())
    steps = lengths[:, None] - 3 + torch.arange(3)
    assert torch.equal(loss.trained_mask(batch), steps >= 0)
    for step in range(6):
        rows, slots = (steps == step).nonzero(as_tuple=True)
        if not len(rows):
            continue
        one = small_loss(networks, history_length=step + 1, **kwargs)
        one.qvalue_network_params.data.copy_(loss.qvalue_network_params.data)
        one.target_qvalue_network_params.data.copy_(loss.target_qvalue_network_params.data)
        reference = one(batch[rows, : step + 1].exclude(("collector", "mask")))
        for key in ("loss_qvalue", "loss_actor", "loss_predictor", "q_value", "q_target"):
            assert torch.allclose(out[key][rows, slots], reference[key], atol=1e-5), (step, key)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_padded_positions_never_matter(trained_positions):
    loss = small_loss(alpha_init=0.2, bound_weight=0.3, trained_positions=trained_positions)
    steps = loss.slice_length
    lengths = torch.tensor([steps, 3, 2, 1, 0, steps, 1, 2])  # row 4: padding only
    batch = with_real_steps(slice_batch(batch=8, steps=steps, terminated_fraction=0.3), lengths)
    trained = loss.trained_mask(batch)
    slots = torch.arange(trained_positions)
    expected = (lengths[:, None] - trained_positions + slots) >= 0
    assert torch.equal(trained, expected.squeeze(-1) if trained_positions == 1 else expected)

    def run(data, reduction):
        loss.reduction = reduction
        torch.manual_seed(0)
        return loss(data.clone())

    out = run(batch, "none")
    padding = ~batch["collector", "mask"]
    corrupted = batch.clone()
    for key in ("observation", "action", ("next", "observation"), ("next", "reward")):
        corrupted[key][padding] = 1e3
    corrupted["next", "terminated"][padding] = True
    corrupted_out = run(corrupted, "none")
    for key in out.keys():
        assert torch.equal(out[key], corrupted_out[key]), key
        if key not in ("alpha", "beta"):
            assert (out[key][~trained] == 0).all(), key
    # the reductions run over the trained transitions only
    for reduction in ("mean", "sum"):
        reduced = run(corrupted, reduction)
        for key in out.keys():
            values = out[key][trained]
            expected = values.sum() if reduction == "sum" and key in LOSS_KEYS else values.mean()
            assert torch.allclose(reduced[key], expected, rtol=1e-5, atol=1e-6), (reduction, key)
        assert torch.allclose(reduced["q_target_std"], out["q_target"][trained].std())


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_each_slot_trains_the_transition_at_its_step(trained_positions):
    loss = small_loss(alpha_init=0.2, trained_positions=trained_positions, reduction="none")
    steps = loss.slice_length
    lengths = torch.tensor([steps, 2, 1, steps])
    batch = with_real_steps(slice_batch(batch=4, steps=steps), lengths)
    torch.manual_seed(0)
    q_target = loss(batch.clone())["q_target"].reshape(4, trained_positions)
    trained = loss.trained_mask(batch).reshape(4, trained_positions)
    for slot in range(trained_positions):
        rows = trained[:, slot].nonzero().squeeze(-1)
        shifted = batch.clone()
        shifted["next", "reward"][rows, lengths[rows] - trained_positions + slot] += 5.0
        torch.manual_seed(0)
        got = loss(shifted)["q_target"].reshape(4, trained_positions)
        expected = q_target.clone()
        expected[rows, slot] += 5.0
        assert torch.allclose(got, expected, atol=1e-4), slot


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_bf16_precision_stays_close_to_fp32(trained_positions):
    """bfloat16 network forwards move every output by < 5e-2 relative (measured: 1.2e-2).

    The worst key is ``loss_qvalue``, a squared TD error; the gradient of each parameter group
    keeps its direction (cosine > 0.98, measured >= 0.993).
    """
    loss = small_loss(alpha_init=0.3, bound_weight=0.4, trained_positions=trained_positions)
    batch = slice_batch(batch=64, steps=loss.slice_length, terminated_fraction=0.2)
    groups = loss.parameter_groups()

    def run(precision):
        loss.total_correlation.precision = precision
        out = _backpropagate_every_loss(loss, batch, seed=0)
        return out, {key: [p.grad for p in params] for key, params in groups.items()}

    full, full_grads = run("fp32")
    half, half_grads = run("bf16")
    assert not torch.is_autocast_enabled("cpu")
    for key in full.keys():
        assert half[key].dtype == torch.float32, key
        assert torch.allclose(half[key], full[key], rtol=5e-2, atol=0.0), key
    for p in loss.parameters():
        assert p.dtype == torch.float32
    for key in ("loss_qvalue", "loss_actor", "loss_predictor"):
        assert all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in half_grads[key])
        cosine = torch.nn.functional.cosine_similarity(
            torch.cat([g.flatten() for g in half_grads[key]]),
            torch.cat([g.flatten() for g in full_grads[key]]),
            dim=0,
        )
        assert cosine > 0.98, (key, cosine)


def test_bound_stays_finite_for_off_policy_uniform_actions():
    """The default (fresh-action) bound stays finite on uniform random actions.

    The stored-action reading diverges there: `benchmarks/bound_divergence.py`.
    """
    torch.manual_seed(0)
    networks = small_networks()
    loss = small_loss(networks, alpha_init=1.0, fixed_alpha=True, bound_weight=0.5)
    optimizers = [torch.optim.Adam(p, lr=1e-3) for p in loss.parameter_groups().values() if p]
    updater = SoftUpdate(loss, tau=0.01)
    data = slice_batch(batch=256, steps=4)
    data["action"] = torch.rand_like(data["action"]) * 2 - 1
    bounds = []
    for step in range(300):
        out = loss(data[torch.randint(0, 256, (32,))])
        for optimizer in optimizers:
            optimizer.zero_grad()
        sum(out[key] for key in LOSS_KEYS).backward()
        for optimizer in optimizers:
            optimizer.step()
        updater.step()
        bounds.append([out["bound_state"].item(), out["bound_action"].item()])
        assert torch.isfinite(out["q_target"]), step
    bounds = torch.tensor(bounds)
    assert torch.isfinite(bounds).all()
    assert bounds.abs().max() < 1e3, bounds.abs().max()


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_ratios_stay_finite_when_a_predictor_is_far_off(trained_positions):
    networks = small_networks()
    with torch.no_grad():
        networks.dynamics_predictor.predictor.norm.bias.fill_(1e4)
        networks.action_predictor.predictor.norm.bias[:ACTION_DIM].fill_(-1e4)
    loss = small_loss(
        networks, alpha_init=0.5, bound_weight=0.5, trained_positions=trained_positions
    )
    out = loss(slice_batch(steps=loss.slice_length))
    total = sum(out[key] for key in LOSS_KEYS)
    total.backward()
    assert all(torch.isfinite(out[key]).all() for key in out.keys())
    assert all(torch.isfinite(p.grad).all() for p in loss.parameters() if p.grad is not None)
    assert out["bound"] < -1e3  # far off, and measured as such


def test_soft_update_moves_target_critic():
    loss = small_loss()
    updater = SoftUpdate(loss, tau=0.01)
    target_before = loss.target_qvalue_network_params.clone()
    loss.qvalue_network_params.apply_(lambda p: p.data.add_(1.0))
    updater.step()
    for after, before in zip(
        loss.target_qvalue_network_params.values(True, True),
        target_before.values(True, True),
        strict=True,
    ):
        assert torch.allclose(after - before, torch.full_like(before, 0.01), atol=1e-5)


def test_parameter_groups_cover_every_parameter_once():
    loss = small_loss()
    groups = loss.parameter_groups()
    flat = [id(p) for params in groups.values() for p in params]
    assert len(flat) == len(set(flat))
    assert set(flat) == {id(p) for p in loss.parameters()}


def test_state_dict_round_trip_reproduces_outputs():
    loss = small_loss(alpha_init=0.2)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
    out = loss(slice_batch())
    sum(out[key] for key in LOSS_KEYS).backward()
    optimizer.step()
    state = copy.deepcopy(loss.state_dict())
    restored = small_loss(small_networks(seed=99), alpha_init=0.7)
    restored.load_state_dict(state)
    _assert_same_outputs(loss, restored, slice_batch(seed=5))


def test_to_device_and_dtype():
    device = "cuda" if torch.cuda.is_available() else "cpu"
    loss = small_loss().to(device)
    out = loss(slice_batch().to(device))
    assert out["loss_actor"].device.type == device
    assert loss.target_entropy.device.type == device
    loss64 = small_loss().double()
    batch64 = slice_batch().apply(lambda x: x.double() if x.is_floating_point() else x)
    assert loss64(batch64)["loss_qvalue"].dtype == torch.float64


def test_set_keys_renames_inputs():
    loss = small_loss()
    loss.set_keys(reward="r", terminated="end")
    batch = slice_batch()
    batch["next", "r"] = batch["next"].pop("reward")
    batch["next", "end"] = batch["next"].pop("terminated")
    assert ("next", "r") in loss.in_keys
    assert torch.isfinite(loss(batch)["loss_qvalue"])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(history_length=0), "history_length must be an integer >= 1, got 0"),
        (dict(trained_positions=0), "trained_positions must be an integer >= 1, got 0"),
        (dict(trained_positions=2.0), "trained_positions must be an integer >= 1, got 2.0"),
        (dict(precision="fp16"), r"precision must be one of \('fp32', 'bf16'\), got 'fp16'"),
        (dict(bound_weight=-0.1), r"bound_weight \(m\) must lie in \[0, 1\], got -0.1"),
        (dict(bound_weight=1.5), r"got 1.5"),
        (dict(reduction="median"), "reduction must be one of"),
        (dict(loss_function="huber"), "'huber'"),
        (dict(alpha_init=0.0), "alpha_init must be > 0"),
        (dict(entropy_init=-1.0), "entropy_init must be > 0"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        small_loss(**kwargs)


def test_positive_m_needs_an_action_predictor():
    with pytest.raises(ValueError, match="action_predictor"):
        small_loss(small_networks(action_predictor=False), bound_weight=0.1)


def test_bad_batches_are_named():
    loss = small_loss(history_length=4)
    with pytest.raises(ValueError, match=r"without a time dimension"):
        loss(slice_batch()[:, -1])
    with pytest.raises(ValueError, match=r"T = history_length \+ trained_positions - 1 = 4; got batch_size=\[16, 3\], whose time dimension is 3"):
        loss(slice_batch(steps=3))
    batch = slice_batch()
    del batch["next", "reward"]
    del batch["action"]
    with pytest.raises(ValueError, match=r"missing the keys \['action', \('next', 'reward'\)\]"):
        loss(batch)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_leading_batch_dims_are_flattened(trained_positions):
    loss = small_loss(reduction="none", trained_positions=trained_positions)
    steps = loss.slice_length
    batch = slice_batch(batch=12, steps=steps).reshape(3, 4, steps)
    shape = (12,) if trained_positions == 1 else (12, trained_positions)
    assert loss(batch)["loss_actor"].shape == shape


def test_sac_preset_is_torchrl_sac_loss_with_groups():
    networks = small_networks()
    loss = make_loss("sac", networks, gamma=0.9)
    assert isinstance(loss, SACLoss)
    out = loss(slice_batch()[:, -1])
    groups = loss_parameter_groups(loss)
    for key, params in groups.items():
        moved = _nonzero_grad_params(loss, out[key])
        assert moved <= _ids(params), key
    with pytest.raises(ValueError, match="unknown algorithm preset 'dreamer'"):
        make_loss("dreamer", networks)


def test_stored_action_reading_is_available():
    loss = small_loss(alpha_init=0.2, bound_weight=0.5, stored_action_bound=True)
    out = loss(slice_batch())
    assert torch.isfinite(out["bound_action"])
    fresh = small_loss(alpha_init=0.2, bound_weight=0.5)
    torch.manual_seed(0)
    a = fresh(slice_batch())["bound_action"]
    torch.manual_seed(0)
    b = loss(slice_batch())["bound_action"]
    assert not torch.allclose(a, b)


def test_value_estimator_only_td0():
    loss = small_loss()
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.5)
    assert loss.gamma == 0.5
    with pytest.raises(ValueError, match="TD0"):
        loss.make_value_estimator(ValueEstimators.GAE)


@pytest.mark.slow
def test_torch_compile_forward_matches_eager():
    networks = small_networks()
    # compiled code draws its random numbers differently: pin the noise to ~1e-4 to compare
    _near_deterministic(networks)
    # and alpha at 0: the value of the bound itself is random (log f(z | s) at a sampled z)
    loss = small_loss(
        networks, alpha_init=0.0, fixed_alpha=True, bound_weight=0.3, entropy_init=1e-6
    )
    batch = slice_batch()
    compiled = torch.compile(loss)
    eager = loss(batch.clone())
    out = compiled(batch.clone())
    for key in ("loss_qvalue", "loss_actor"):
        assert torch.allclose(out[key], eager[key], rtol=1e-3, atol=1e-3), key
    sum(out[key] for key in LOSS_KEYS).backward()
    assert all(torch.isfinite(p.grad).all() for p in loss.parameters() if p.grad is not None)


def test_loss_is_an_mtc_loss_module():
    assert isinstance(small_loss(), MTCLoss)
    assert MTCLoss.default_value_estimator == ValueEstimators.TD0


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
def test_every_output_key_agrees_across_predictor_passes_and_reductions(trained_positions):
    """At a fixed seed every output key, diagnostics included, is the same number whichever
    predictor pass and reduction computes it."""
    loss = small_loss(alpha_init=0.3, bound_weight=0.4, trained_positions=trained_positions)
    steps = loss.slice_length
    batch = slice_batch(steps=steps, terminated_fraction=0.3)
    mask = torch.ones(16, steps, dtype=torch.bool)
    mask[:4, 3:] = False  # three real steps: every trained position is real
    batch.set(("collector", "mask"), mask)

    def run(fused, reduction):
        loss.total_correlation.fused_predictor_pass, loss.reduction = fused, reduction
        torch.manual_seed(3)
        return loss(batch.clone())

    reference = run(True, "none")
    assert set(reference.keys()) == set(loss.out_keys)
    for fused in (True, False):
        per_sample = run(fused, "none")
        for key in reference.keys():
            assert torch.equal(per_sample[key], reference[key]), (fused, key)
        for reduction, reduce in (("mean", torch.mean), ("sum", torch.sum)):
            out = run(fused, reduction)
            assert set(out.keys()) == set(reference.keys()) | {"q_target_std"}
            for key in reference.keys():
                if key in LOSS_KEYS:
                    expected = reduce(reference[key])
                else:  # the multipliers as they are, the diagnostics' mean
                    expected = reference[key].flatten()[0] if key in ("alpha", "beta") else reference[key].mean()
                assert torch.equal(out[key], expected), (fused, reduction, key)
            assert torch.equal(out["q_target_std"], reference["q_target"].std())


def test_state_dict_names_the_tc_multiplier_log_tc_alpha():
    loss = small_loss(alpha_init=0.2)
    state = loss.state_dict()
    assert "log_tc_alpha" in state and "log_alpha" not in state
    restored = small_loss(small_networks(seed=99), alpha_init=0.7)
    restored.load_state_dict(state)
    assert torch.equal(restored.log_tc_alpha, loss.log_tc_alpha)


def test_set_keys_accepts_nested_keys():
    loss = small_loss(alpha_init=0.2)
    batch = slice_batch(terminated_fraction=0.3)
    torch.manual_seed(0)
    expected = loss(batch.clone())
    loss.set_keys(
        reward=("agent", "reward"), done=("agent", "done"), terminated=("agent", "terminated")
    )
    nested = batch.clone()
    for name in ("reward", "done", "terminated"):
        nested["next", "agent", name] = nested["next"].pop(name)
    assert ("next", "agent", "reward") in loss.in_keys
    assert ("next", "agent", "terminated") in loss.in_keys
    torch.manual_seed(0)
    got = loss(nested)
    for key in expected.keys():
        assert torch.equal(expected[key], got[key]), key


def test_set_vmap_randomness_rebuilds_the_vmapped_critic():
    loss = small_loss()
    batch = slice_batch()
    torch.manual_seed(0)
    expected = loss(batch.clone())
    loss.set_vmap_randomness("same")
    assert loss.vmap_randomness == "same"
    torch.manual_seed(0)
    got = loss(batch.clone())
    for key in expected.keys():
        assert torch.equal(expected[key], got[key]), key


def test_value_estimator_is_a_td0_estimator_with_the_loss_discount():
    loss = small_loss()
    estimator = loss.value_estimator
    assert isinstance(estimator, TD0Estimator)
    assert estimator.gamma.item() == pytest.approx(0.99)
    loss.set_keys(reward="r")
    assert estimator.tensor_keys.reward == "r"
    loss.set_keys(reward=None)

    batch = slice_batch()
    torch.manual_seed(0)
    before = loss(batch.clone())["q_target"]
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    assert loss.gamma == pytest.approx(0.9) and loss.value_estimator.gamma.item() == pytest.approx(0.9)
    torch.manual_seed(0)
    assert not torch.allclose(loss(batch.clone())["q_target"], before)
    loss.gamma = 0.5
    assert loss.value_estimator.gamma.item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="gamma must lie in"):
        loss.make_value_estimator(gamma=1.5)

    # the discount is saved with the estimator and restored with it
    restored = small_loss()
    restored.load_state_dict(loss.state_dict())
    assert restored.gamma == pytest.approx(0.5)
    assert restored.value_estimator.gamma.item() == pytest.approx(0.5)


@pytest.mark.parametrize("trained_positions", TRAINED_POSITIONS)
@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_out_keys_are_the_keys_of_the_output(reduction, trained_positions):
    loss = small_loss(reduction=reduction, trained_positions=trained_positions)
    out = loss(slice_batch(steps=loss.slice_length))
    assert sorted(loss.out_keys) == sorted(out.keys())


def test_the_critic_output_key_is_read_from_the_critic():
    networks = small_networks()
    reference = small_loss(networks)
    # ValueOperator names its output "state_value" when no in_key is literally "action"
    critic = ValueOperator(networks.qvalue.module, in_keys=["observation", ("agent", "action")])
    assert critic.out_keys == ["state_value"]
    loss = MTCLoss(
        networks.encoder,
        networks.policy,
        critic,
        networks.dynamics_predictor,
        networks.action_predictor,
        history_length=4,
    )
    assert loss.tensor_keys.state_action_value == "state_value"
    loss.set_keys(action=("agent", "action"))
    loss.qvalue_network_params.data.copy_(reference.qvalue_network_params.data)
    loss.target_qvalue_network_params.data.copy_(reference.target_qvalue_network_params.data)
    batch = slice_batch()
    torch.manual_seed(0)
    expected = reference(batch.clone())
    renamed = batch.clone()
    renamed["agent", "action"] = renamed.pop("action")
    torch.manual_seed(0)
    got = loss(renamed)
    for key in expected.keys():
        assert torch.equal(expected[key], got[key]), key

    loss.set_keys(state_action_value="q")
    with pytest.raises(ValueError, match=r"state_action_value='q' is not written by the critic"):
        loss(renamed)
    two_outputs = ValueOperator(
        networks.qvalue.module, in_keys=["observation", "action"], out_keys=["a", "b"]
    )
    with pytest.raises(ValueError, match=r"the critic writes \['a', 'b'\]"):
        MTCLoss(
            networks.encoder,
            networks.policy,
            two_outputs,
            networks.dynamics_predictor,
            networks.action_predictor,
        )


@pytest.mark.parametrize("preset", ["mtc", "sac"])
def test_parameter_groups_give_the_shared_pixel_trunk_to_the_critic(preset):
    torch.manual_seed(0)
    networks = make_pixel_mtc_networks(
        Bounded(-1.0, 1.0, shape=(2,)),
        actor_hidden=(32,),
        critic_hidden=(32,),
        observation_key="pixels",
    )
    loss = make_loss(preset, networks, history_length=3 if preset == "mtc" else 1)
    groups = loss_parameter_groups(loss)
    trunk = _ids(networks.encoder.shared_trunk.parameters())
    # critic head 4 + trunk 12; encoder MLP 6 + policy 4
    assert len(groups["loss_qvalue"]) == 16 and len(groups["loss_actor"]) == 10
    assert trunk <= _ids(groups["loss_qvalue"])
    assert not trunk & _ids(groups["loss_actor"])
    flat = [id(p) for params in groups.values() for p in params]
    assert len(flat) == len(set(flat))
    assert set(flat) == _ids(loss.parameters())


def test_presets_fix_only_what_differs_from_mtc():
    # the MTC presets differ from MTC in the action bound and H only; the others train one step
    assert {name: dict(row.fixes) for name, row in PRESETS.items() if row.regularised} == {
        "mtc": {}, "mtc_noa": {"bound_weight": 0.0}, "rpc": {"history_length": 1, "bound_weight": 0.0}
    }
    assert all(row.fixes["trained_positions"] == 1 for row in PRESETS.values() if not row.regularised)
    assert (PRESETS["lz_sac"].fixes["history_length"], PRESETS["spac"].fixes["history_length"]) == (50, 20)
    with pytest.raises(TypeError):
        PRESETS["mtc"].fixes["bound_weight"] = 0.0
    assert preset_value("rpc", "history_length", 8) == 1
    assert preset_value("mtc_noa", "bound_weight", 1e-6) == 0.0
    assert preset_value("mtc_noa", "history_length", 5) == 5
    assert preset_value("mtc", "bound_weight", 1e-6) == 1e-6
    with pytest.raises(ValueError, match="unknown algorithm preset 'dreamer'"):
        preset_value("dreamer", "history_length", 8)


def test_make_loss_keeps_mtc_defaults_and_takes_what_presets_leave_free():
    networks = small_networks()
    mtc = make_loss("mtc", networks)
    assert mtc.history_length == 8 and mtc.bound_weight == 1e-6
    noa = make_loss("mtc_noa", networks, history_length=4, target_bound=-3.0)
    assert noa.history_length == 4 and noa.bound_weight == 0.0 and noa.action_predictor is None
    assert noa.target_bound == -3.0
    # restating a fixed value is allowed
    rpc = make_loss("rpc", networks, history_length=1, bound_weight=0.0)
    assert rpc.history_length == 1
    # the sac preset takes SAC's settings and refuses the arguments only MTC has, by name
    sac = make_loss("sac", networks, entropy_init=0.2, fixed_alpha=False, policy_history=3)
    assert isinstance(sac, SACLoss)
    for name in ("lr", "bound_weight", "alpha_init", "precision"):
        with pytest.raises(TypeError, match=rf"unknown loss arguments for preset 'sac': \['{name}'\]; it takes"):
            make_loss("sac", networks, **{name: 1e-3})


@pytest.mark.parametrize(
    "preset, arguments, message",
    [
        ("rpc", {"history_length": 8}, "preset 'rpc' fixes history_length=1; got history_length=8"),
        (
            "rpc",
            {"bound_weight": 1e-6},
            "preset 'rpc' fixes bound_weight=0.0; got bound_weight=1e-06",
        ),
        (
            "mtc_noa",
            {"bound_weight": 0.5},
            "preset 'mtc_noa' fixes bound_weight=0.0; got bound_weight=0.5",
        ),
        ("sac", {"history_length": 8}, "preset 'sac' fixes history_length=1; got history_length=8"),
    ],
)
def test_make_loss_refuses_arguments_that_contradict_the_preset(preset, arguments, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make_loss(preset, small_networks(), **arguments)
