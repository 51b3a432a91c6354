"""History-based policies (the appendix's MTC-history and SAC-history) on real envs, at a tiny size."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.test_recipe import ENV, run_recipe
from torchrl_mtc.data import make_slice_replay_buffer
from torchrl_mtc.data.safe_dump import load_state
from torchrl_mtc.envs import make_env
from torchrl_mtc.modules import (
    GaussianEncoder,
    HistoryEncoder,
    NetworkSpec,
    make_actor,
    make_mtc_networks,
    make_policy,
    with_observation_history,
)
from torchrl_mtc.modules.history import window_latents
from torchrl_mtc.objectives import MTCLoss, make_loss
from torchrl_mtc.recipes.run_config import register_resolvers, validate_config
from torchrl_mtc.training import load_policy, make_collector, network_spec, policy_payload

ROOT = Path(__file__).resolve().parents[1]
register_resolvers()

OBS_DIM = 9  # finger spin
SIZES = {"latent_dim": 6, "encoder_hidden": (16,), "actor_hidden": (16,), "critic_hidden": (16,),
         "predictor_lstm_hidden": 8, "predictor_mlp_hidden": (8,)}


def _finger(episode_length: int, seed: int = 0):
    return make_env("dmc", "spin", domain="finger", episode_length=episode_length, seed=seed)


def _collect(history: int, frames: int, episode_length: int = 10) -> tuple:
    """``frames`` transitions of a history actor on finger spin: (networks, flat batch)."""
    torch.manual_seed(0)
    env = with_observation_history(_finger(episode_length), history)
    networks = make_mtc_networks(OBS_DIM, env.action_spec_unbatched, **SIZES, policy_history=history)
    collector = make_collector(
        env, networks.actor, total_frames=frames, frames_per_batch=frames, init_random_frames=0
    )
    batch = next(iter(collector)).reshape(-1)
    collector.shutdown()
    return networks, batch


def test_stacked_observation_is_zero_padded_then_the_last_h_observations():
    history, episode_length = 3, 4
    env = with_observation_history(_finger(episode_length), history)
    assert env.observation_spec["observation_history"].shape == (history * OBS_DIM,)
    rollout = env.rollout(10, break_when_any_done=False)  # episodes at steps 0-3, 4-7, 8-9
    assert rollout["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [3, 7]
    observations, stacks = rollout["observation"], rollout["observation_history"]
    for t in range(10):
        start = t - t % episode_length
        expected = [observations[s] if s >= start else torch.zeros(OBS_DIM) for s in range(t - 2, t + 1)]
        assert torch.equal(stacks[t], torch.cat(expected)), t
        after = torch.cat([stacks[t, OBS_DIM:], rollout["next", "observation"][t]])
        assert torch.equal(rollout["next", "observation_history"][t], after), t
    assert torch.equal(stacks[0, : 2 * OBS_DIM], torch.zeros(2 * OBS_DIM))
    assert torch.equal(stacks[4, : 2 * OBS_DIM], torch.zeros(2 * OBS_DIM))  # a new episode


def test_history_one_is_todays_actor_env_and_loss():
    spec = NetworkSpec("observation", (OBS_DIM,), **SIZES)
    env = _finger(20)
    assert spec.policy_history == 1 and spec.actor_observation_key == "observation"
    assert spec.stack_history(env) is env and with_observation_history(env, 1) is env
    action_spec = env.action_spec_unbatched
    torch.manual_seed(0)
    actor = spec.build_actor(action_spec)
    torch.manual_seed(0)
    encoder = GaussianEncoder(OBS_DIM, 6, (16,))
    today = make_actor(encoder, make_policy(6, action_spec, (16,)))
    assert list(actor.state_dict()) == list(today.state_dict())
    assert all(torch.equal(value, today.state_dict()[key]) for key, value in actor.state_dict().items())
    observations = env.rollout(20).select("observation")
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(mode):
            torch.manual_seed(1)
            ours = actor(observations.clone())
            torch.manual_seed(1)
            theirs = today(observations.clone())
        assert set(ours.keys(True, True)) == set(theirs.keys(True, True))
        assert all(torch.equal(ours[key], theirs[key]) for key in ours.keys(True, True))

    networks, batch = _collect(1, 40)
    replay = make_slice_replay_buffer(100, slice_length=3, num_slices=8)
    replay.extend(batch)
    sample = replay.sample()
    losses = []
    for arguments in ({}, {"policy_history": 1}):
        torch.manual_seed(2)
        loss = MTCLoss(networks.encoder, networks.policy, networks.qvalue, networks.dynamics_predictor,
                       networks.action_predictor, history_length=3, **arguments)
        torch.manual_seed(3)
        losses.append(loss(sample.clone()))
    assert all(torch.equal(losses[0][key], losses[1][key]) for key in losses[0].keys())


def test_history_loss_trains_encoder_and_policy_from_real_slices():
    networks, batch = _collect(3, 60)
    assert networks.actor.in_keys == ["observation_history"]
    replay = make_slice_replay_buffer(1000, slice_length=5, num_slices=16)
    replay.extend(batch.exclude("observation_history", ("next", "observation_history")))
    torch.manual_seed(0)
    sample = replay.sample()
    assert (~sample["collector", "mask"]).any()  # slices cut at an episode start: padded windows
    loss = MTCLoss(networks.encoder, networks.policy, networks.qvalue, networks.dynamics_predictor,
                   networks.action_predictor, history_length=4, trained_positions=2, policy_history=3,
                   fused_predictor_pass=False)
    out = loss(sample)
    assert all(torch.isfinite(out[key]) for key in loss.loss_keys)
    out["loss_actor"].backward()
    first_layer = networks.policy.module[0].module[0][0].weight
    assert first_layer.shape[1] == 3 * 6
    oldest_latent = first_layer.grad[:, :6]
    assert oldest_latent.abs().sum() > 0  # the policy's gradient reads the oldest latent too
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in networks.encoder.parameters())


def test_the_loss_reads_the_history_the_actor_saw():
    """The windows MTCLoss builds from replay slices are the actor's input at collection time.

    With the encoder's scale at exp(-30) its samples are its means, and the stack the actor saw
    (kept in the replay here) gives the reference: ``HistoryEncoder`` on it.
    """
    networks, batch = _collect(3, 60)
    encoder = networks.encoder
    encoder.log_std_min, encoder.log_std_max = -31.0, -30.0
    replay = make_slice_replay_buffer(1000, slice_length=5, num_slices=32)
    replay.extend(batch)
    torch.manual_seed(0)
    sample = replay.sample()
    lengths = sample["collector", "mask"].sum(-1, keepdim=True)
    assert (lengths < 5).any() and (lengths == 5).any()
    steps = (lengths - 2 + torch.arange(2)).clamp_min(0)  # the last K = 2 real steps of each row
    trained = (lengths - 2 + torch.arange(2)) >= 0
    rows = torch.arange(32).unsqueeze(-1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        seen = HistoryEncoder(encoder, 3)(sample.clone())["latent_history"][rows, steps]
        seen_next = HistoryEncoder(encoder, 3, in_key=("next", "observation_history"))(sample.clone())
    seen_next = seen_next["latent_history"][rows, steps]

    loss = MTCLoss(encoder, networks.policy, networks.qvalue, networks.dynamics_predictor,
                   networks.action_predictor, history_length=4, trained_positions=2, policy_history=3)
    with torch.no_grad():
        means, _ = encoder.distribution_params(sample["observation"])
        next_means, _ = encoder.distribution_params(sample["next", "observation"][rows, steps])
        built = loss.total_correlation.policy_latents(means, next_means, steps, sample["observation"])
        padding = encoder.distribution_params(torch.zeros(OBS_DIM))[0].expand(32, 2, 6)
        windows = window_latents(means, padding, steps, 3)
    torch.testing.assert_close(built[0][trained], seen[trained], rtol=0, atol=1e-6)
    torch.testing.assert_close(built[1][trained], seen_next[trained], rtol=0, atol=1e-6)
    torch.testing.assert_close(windows[trained], seen[trained], rtol=0, atol=1e-6)


def test_old_policy_files_load_as_history_one(tmp_path):
    spec = NetworkSpec("observation", (OBS_DIM,), **SIZES)
    env = _finger(20)
    actor = spec.build_actor(env.action_spec_unbatched)
    payload = policy_payload(spec, actor, env.action_spec_unbatched, {"task": "finger_spin"})
    del payload["networks"]["policy_history"]  # as written before the field existed
    torch.save(payload, tmp_path / "policy.pt")
    loaded, saved = load_policy(tmp_path / "policy.pt")
    assert network_spec(saved).policy_history == 1 and loaded.in_keys == ["observation"]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        observation = env.reset().select("observation")
        assert torch.equal(loaded(observation.clone())["action"], actor(observation.clone())["action"])


def _config(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_the_history_algos_name_the_ablation_and_its_history_length():
    mtc, sac = _config("algo=mtc_history"), _config("algo=sac_history")
    assert (mtc.algo.name, mtc.algo.preset, mtc.algo.policy_history) == ("mtc_history", "mtc", 8)
    assert (sac.algo.name, sac.algo.preset, sac.algo.policy_history) == ("sac_history", "sac", 8)
    assert _config("algo=mtc_history", "algo.history_length=3").algo.policy_history == 3
    assert _config().algo.policy_history == _config("algo=sac").algo.policy_history == 1
    for cfg in (mtc, sac):
        validate_config(cfg)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["algo=mtc_history", "algo.policy_history=0"],
         "algo.policy_history=0 is not allowed: algo.policy_history must be an integer >= 1"),
        (["algo=sac_history", "algo.policy_history=-2"],
         "algo.policy_history=-2 is not allowed: algo.policy_history must be an integer >= 1"),
        (["algo=mtc_history", "algo.policy_history=9"],
         "algo.policy_history=9 is larger than algo.history_length=8: MTC's policy reads its history"),
        (["algo=sac_history", "algo.policy_history=1001"],
         "algo.policy_history=1001 is longer than an episode of finger_spin (env.episode_length=1000)"),
        (["algo=lz_sac", "algo.policy_history=2"],
         "algo.policy_history=2: algo='lz_sac' trains a policy on the current observation"),
        (["algo=mtc_history", "env=dmc_pixels/finger_spin"],
         "algo.policy_history=3: finger_spin_pixels observes pixels"),
    ],
)
def test_bad_policy_history_is_refused_by_key(overrides, message):
    with pytest.raises(ValueError) as error:
        validate_config(_config(*overrides))
    assert message in str(error.value)


def test_bad_policy_history_is_refused_by_the_library():
    action_spec = _finger(5).action_spec_unbatched
    networks = make_mtc_networks(OBS_DIM, action_spec, **SIZES, policy_history=3)
    with pytest.raises(ValueError, match="policy_history=5 is larger than history_length=4"):
        MTCLoss(networks.encoder, networks.policy, networks.qvalue, networks.dynamics_predictor,
                networks.action_predictor, history_length=4, policy_history=5)
    with pytest.raises(ValueError, match="policy_history must be an integer >= 1, got 0"):
        MTCLoss(networks.encoder, networks.policy, networks.qvalue, networks.dynamics_predictor,
                networks.action_predictor, history_length=4, policy_history=0)
    with pytest.raises(ValueError, match="policy_history must be a positive integer, got 0"):
        NetworkSpec("observation", (OBS_DIM,), policy_history=0)
    with pytest.raises(ValueError, match="policy_history=2 stacks state vectors"):
        NetworkSpec("pixels", (9, 84, 84), dynamics_predictor=False, action_predictor=False, policy_history=2)
    with pytest.raises(ValueError, match="preset 'lz_sac' trains a policy on the current observation"):
        make_loss("lz_sac", networks, policy_history=3, action_spec=action_spec)


def test_the_recipe_refuses_a_bad_policy_history_before_any_work(tmp_path):
    run_dir = tmp_path / "run"
    result = run_recipe(run_dir, "algo=mtc_history", "algo.policy_history=9", check=False)
    assert result.returncode == 2
    assert "algo.policy_history=9 is larger than algo.history_length=8" in result.stderr
    assert not run_dir.exists()


# ----------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module", params=["mtc_history", "sac_history"])
def history_run(request, tmp_path_factory) -> tuple[str, Path]:
    """A tiny finger_spin run of a history algo with policy_history = 3."""
    algo = request.param
    folder = tmp_path_factory.mktemp(algo)
    history = "algo.history_length=3" if algo == "mtc_history" else "algo.policy_history=3"
    run_recipe(folder, f"algo={algo}", history, "collector.total_frames=300", "eval.interval_frames=300",
               "checkpoint.interval_frames=300")
    return algo, folder


@pytest.mark.slow
def test_history_algos_train_end_to_end_and_their_policy_acts_on_a_stack(history_run):
    algo, folder = history_run
    with open(folder / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert int(rows[-1]["frames"]) == 300 and rows[-1]["eval_return"] and rows[-1]["loss_actor"]
    actor, payload = load_policy(folder / "policy.pt")
    assert payload["networks"]["policy_history"] == 3 and payload["metadata"]["algo"] == algo
    assert payload["networks"]["architecture"] == ("mtc" if algo == "mtc_history" else "sac")
    assert actor.in_keys == ["observation_history"]
    env = network_spec(payload).stack_history(_finger(20))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(5, actor)
    assert rollout["observation_history"].shape == (5, 3 * OBS_DIM)
    assert rollout["action"].shape == (5, 2) and (rollout["action"].abs() <= 1).all()
    stored = {
        tuple(entry["key"])
        for entry in load_state(folder / "checkpoints" / "replay_000000000300")["storage"]["entries"]
    }
    # SAC's loss reads the stack from the replay; MTC's rebuilds it from the slices
    assert (("observation_history",) in stored) == (algo == "sac_history")
    assert ("observation",) in stored


@pytest.mark.slow
def test_evaluate_stacks_the_history_of_the_policy(history_run, tmp_path):
    algo, folder = history_run
    arguments = [f"run={folder}", "sweep=obs_noise", "levels=[0.1]", "episodes=2", "max_steps=20",
                 "metrics=false", f"out={tmp_path}"]
    result = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), *arguments],
                            cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with open(tmp_path / "robustness_obs_noise.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(row["method"], row["perturbation"], row["level"], row["episode"]) for row in rows] == [
        (algo, "obs_noise", "0.1", "0"), (algo, "obs_noise", "0.1", "1")
    ]
