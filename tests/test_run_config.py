"""The recipe's config checks: every bad value is refused by name before a run starts."""

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_mtc.objectives import loss_parameter_groups
from torchrl_mtc.recipes import run_config
from torchrl_mtc.recipes.mtc_sac_utils import make_loss_module, make_network_spec, make_task_env
from torchrl_mtc.recipes.run_config import (
    available_options,
    check_group_choices,
    register_resolvers,
    validate_config,
)
from torchrl_mtc.recipes.run_folder import config_differences, resumed_config
from torchrl_mtc.training import make_optimizers

ROOT = Path(__file__).resolve().parents[1]
register_resolvers()


def _config(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_the_defaults_and_every_algo_validate():
    for algo in set(available_options("algo")) - {"curl", "sac_ae"}:
        validate_config(_config(f"algo={algo}"))
    for algo in ("curl", "sac_ae"):
        validate_config(_config(f"algo={algo}", "env=dmc_pixels/finger_spin"))
        with pytest.raises(ValueError, match=f"algo='{algo}' trains a pixel trunk"):
            validate_config(_config(f"algo={algo}"))
    with pytest.raises(ValueError, match="algo=.rpc_orig. reads states; .* observes pixels"):
        validate_config(_config("algo=rpc_orig", "env=dmc_pixels/finger_spin"))


def test_presets_fix_their_values_and_tasks_give_theirs():
    assert _config("algo=rpc").algo.history_length == 1
    assert _config("algo=rpc").algo.bound_weight == 0.0
    assert _config("algo=mtc_noa").algo.bound_weight == 0.0
    assert _config("algo=mtc_noa").algo.history_length == 8
    # the campaign's pinned code has no mtc_noa_fast_dual config and trains it with these overrides
    assert _config("algo=mtc_noa_fast_dual").algo == _config(
        "algo=mtc_noa", "algo.alpha_lr=1e-3", "algo.name=mtc_noa_fast_dual"
    ).algo
    pixels = _config("env=dmc_pixels/finger_spin")
    assert (pixels.algo.history_length, pixels.algo.bound_weight, pixels.algo.target_bound) == (3, 1e-4, -10.0)
    assert pixels.network.latent_dim == 50 and pixels.replay.capacity == 100_000
    assert _config("env=dmc/cheetah_run").algo.target_bound == -0.5
    assert _config("env=dmc/hopper_stand").env.batch_size == 512


@pytest.mark.parametrize(
    "override, message",
    [
        ("collector.total_frames=-100", "collector.total_frames=-100 is not allowed: collector.total_frames must be an integer >= 1"),
        ("perturbation.mass_scale=0", "perturbation.mass_scale=0: scale must be finite and > 0, got 0."),
        ("perturbation.mass_scale=inf", "perturbation.mass_scale=inf: scale must be finite and > 0"),
        ("perturbation.mass_scale=[0.5,0]", "perturbation.mass_scale=[0.5, 0]: scale range bounds must be"),
        ("perturbation.obs_noise_std=-0.1", "perturbation.obs_noise_std=-0.1: obs_noise_std must be finite and >= 0"),
        ("+perturbation.shake=1", "perturbation.shake=1: not a perturbation; known: obs_noise_std, action_noise_std"),
        ("threads=0", "threads=0 is not allowed: threads must be null (torch's default) or an integer >= 1"),
        ("eval.episodes=0", "eval.episodes=0 is not allowed"),
        ("optim.lr=abc", "optim.lr='abc' is not allowed: optim.lr must be a finite number > 0"),
        ("optim.lr=-1", "optim.lr=-1 is not allowed"),
        ("seed=abc", "seed='abc' is not allowed: seed must be an integer >= 0"),
        ("eval.interval_frames=0", "eval.interval_frames=0 is not allowed"),
        ("collector.frames_per_batch=0", "collector.frames_per_batch=0 is not allowed"),
        ("optim.tau=0", "optim.tau=0 is not allowed: optim.tau must be a number in (0.0, 1.0]"),
        ("algo.gamma=1.5", "algo.gamma=1.5 is not allowed"),
        ("algo.bound_weight=2", "algo.bound_weight=2 is not allowed"),
        ("network.actor_hidden=[0]", "network.actor_hidden"),
        ("network.critic_hidden=[]", "network.critic_hidden"),
        ("device=tpu", "device='tpu' is not a torch device"),
        ("env.batch_size=0", "env.batch_size=0 is not allowed"),
        ("algo.fixed_alpha=yes", "algo.fixed_alpha='yes' is not allowed: algo.fixed_alpha must be true or false"),
        ("algo.preset=dreamer", "algo.preset='dreamer' is not allowed: algo.preset must be one of ['curl'"),
    ],
)
def test_bad_values_are_refused_by_name(override, message):
    with pytest.raises(ValueError) as error:
        validate_config(_config(override))
    assert message in str(error.value)


def test_a_perturbation_error_of_keys_together_names_each_of_them():
    validate_config(_config("+perturbation.obs_dropped_duration=0"))  # off: the duration is not used
    with pytest.raises(ValueError) as error:
        validate_config(_config("+perturbation.obs_dropped=0.5", "+perturbation.obs_dropped_duration=0"))
    assert str(error.value) == (
        "perturbation.obs_dropped=0.5, perturbation.obs_dropped_duration=0: "
        "duration must be an integer >= 1, got 0."
    )


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_on_a_machine_without_it_is_refused():
    with pytest.raises(ValueError, match="device='cuda' asks for CUDA, which this machine does not have"):
        validate_config(_config("device=cuda"))


@pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="wandb is installed")
def test_a_logger_whose_package_is_missing_is_refused():
    with pytest.raises(ValueError, match="needs the 'wandb' package"):
        validate_config(_config("logger=wandb"))


def test_group_choices_accept_sweeps_and_name_bad_options():
    check_group_choices(["algo=mtc,sac", "seed=0,1,2", "env=dmc/walker_walk", "algo=choice(mtc,sac)"])
    with pytest.raises(ValueError, match="algo=mtc,sacc: unknown algo option 'sacc'; available algo options: .*mtc_noa, mtc_noa_fast_dual, rpc, rpc_orig, sac"):
        check_group_choices(["algo=mtc,sacc"])
    with pytest.raises(ValueError, match="env=_state: unknown env option '_state'"):
        check_group_choices(["env=_state"])


def test_a_preset_refuses_a_value_it_fixes_by_its_key():
    with pytest.raises(ValueError) as error:
        validate_config(_config("algo=rpc", "algo.history_length=8"))
    assert str(error.value) == (
        "algo.history_length=8 is not allowed: algo.history_length must be 1, which algo='rpc' fixes."
    )


def test_rpc_orig_brings_its_network_and_optimiser():
    cfg = _config("algo=rpc_orig")
    network = OmegaConf.to_container(cfg.network, resolve=True)
    assert network["latent_dim"] == 10 and network["actor_hidden"] == [] and network["critic_hidden"] == [256, 256]
    assert (cfg.optim.lr, cfg.optim.tau, cfg.optim.target_update_interval) == (3e-4, 0.005, 1)
    validate_config(cfg)
    # the other algos keep the defaults, and a value it does not fix is still free
    assert _config("algo=mtc").network.latent_dim == 30 and _config("algo=sac").optim.lr == 1e-4
    validate_config(_config("algo=rpc_orig", "algo.kl_constraint=0.3", "seed=3"))


@pytest.mark.parametrize(
    "overrides, refused",
    [
        (
            ["network=paper"],
            "network.latent_dim=30 (rpc_orig uses 10), network.actor_hidden=[1024, 1024] (rpc_orig uses []), "
            "network.critic_hidden=[1024, 1024] (rpc_orig uses [256, 256])",
        ),
        (["network.latent_dim=30"], "network.latent_dim=30 (rpc_orig uses 10)"),
        (["optim.lr=1e-4", "optim.tau=0.01"], "optim.lr=0.0001 (rpc_orig uses 0.0003), optim.tau=0.01 (rpc_orig uses 0.005)"),
    ],
)
def test_rpc_orig_refuses_a_network_or_optimiser_that_contradicts_its_own(overrides, refused):
    cfg = _config("algo=rpc_orig", *overrides)
    assert cfg.network.latent_dim != 10 or cfg.optim.lr != 3e-4  # the command line's group option or value wins
    with pytest.raises(ValueError) as error:
        validate_config(cfg)
    assert str(error.value) == (
        "algo='rpc_orig' trains with its own network and optim settings (algo.fixes); refused: "
        f"{refused}. Drop these overrides."
    )


def test_fixed_alpha_is_checked_by_preset():
    validate_config(_config("algo=lz_sac", "algo.fixed_alpha=true"))
    validate_config(_config("algo=mtc", "algo.fixed_alpha=true", "algo.alpha_init=0"))  # a fixed multiplier may be 0
    with pytest.raises(ValueError, match=r"algo.alpha_init=0 is not allowed: algo.alpha_init must be a finite number > 0"):
        validate_config(_config("algo=mtc", "algo.alpha_init=0"))
    with pytest.raises(ValueError) as error:
        validate_config(_config("algo=rpc_orig", "algo.fixed_alpha=true"))
    assert str(error.value) == (
        "algo.fixed_alpha=True is not allowed: algo.fixed_alpha must be false: algo='rpc_orig' learns its temperature."
    )


@pytest.mark.parametrize("algo, key", [("lz_sac", "loss_alpha"), ("sac", "loss_alpha"), ("mtc", "loss_tc_alpha")])
def test_the_recipe_builds_no_optimizer_for_a_fixed_alpha(algo, key):
    def build(*overrides: str):
        cfg = _config(f"algo={algo}", "network=tiny", *overrides)
        env = make_task_env(cfg, 0, train=True)
        loss = make_loss_module(cfg, make_network_spec(cfg, env).build(env.action_spec_unbatched), env)
        env.close()
        return loss, make_optimizers(loss_parameter_groups(loss), cfg.optim.lr, cfg.algo.get("alpha_lr"))

    loss, optimizers = build("algo.fixed_alpha=true")
    assert key not in optimizers
    alpha = loss.alpha if key == "loss_tc_alpha" else loss.log_alpha.exp()
    torch.testing.assert_close(alpha, torch.tensor(1e-6 if key == "loss_tc_alpha" else 0.1))
    assert key in build()[1]


def test_a_resume_lists_only_what_the_command_line_changed():
    saved = OmegaConf.create(OmegaConf.to_container(_config("env=dmc/walker_walk", "seed=3"), resolve=True))
    composed = _config("optim.lr=0.5", "logger=tensorboard")
    merged = resumed_config(saved, composed, ["resume=x", "optim.lr=0.5", "logger=tensorboard"])
    assert config_differences(saved, merged) == ["optim.lr: 0.0001 -> 0.5"]
    assert merged.logger.backend == "tensorboard" and merged.env.name == "walker_walk" and merged.seed == 3


def test_a_run_saved_before_a_setting_existed_resumes_with_its_default():
    saved = OmegaConf.create(OmegaConf.to_container(_config(), resolve=True))
    del saved.collector["num_envs"]
    merged = resumed_config(saved, _config(), ["resume=x"])
    assert merged.collector.num_envs == 1 and config_differences(saved, merged) == []
    validate_config(merged)


def test_trained_positions_split_the_batch_into_whole_slices():
    validate_config(_config("algo.trained_positions=8", "precision=bf16"))
    assert _config("algo=sac").algo.trained_positions == 1
    with pytest.raises(ValueError, match="env.batch_size=256 transitions per update is not a multiple of algo.trained_positions=7"):
        validate_config(_config("algo.trained_positions=7"))
    with pytest.raises(ValueError, match="precision='fp16' is not allowed"):
        validate_config(_config("precision=fp16"))


@pytest.mark.parametrize("native", [True, False])
def test_precision_auto_picks_bf16_only_where_the_cpu_has_it_in_hardware(monkeypatch, native):
    monkeypatch.setattr(run_config, "cpu_has_native_bf16", lambda: native)
    validate_config(_config("precision=auto"))
    cpu = torch.device("cpu")
    assert run_config.resolve_precision("auto", cpu) == ("bf16" if native else "fp32")
    assert run_config.resolve_precision("fp32", cpu) == "fp32"
    assert run_config.resolve_precision("bf16", cpu) == "bf16"
    with pytest.raises(ValueError, match="precision='fp16' is not allowed: precision must be fp32, bf16 or auto"):
        validate_config(_config("precision=fp16"))
