"""Every task under ``configs/env/`` builds its env from its composed config and steps it."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_mtc.envs import env_suite, make_env
from torchrl_mtc.recipes.run_config import available_options

ROOT = Path(__file__).resolve().parents[1]

TASKS = available_options("env", ROOT / "configs")


def _env_config(option: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose("config", overrides=[f"env={option}"])
    return OmegaConf.to_container(cfg.env, resolve=True)


def test_the_paper_tasks_are_configured():
    assert len(TASKS) == 26  # the paper's 22 and four gymnasium MuJoCo tasks
    assert sum(task.startswith("gym/") for task in TASKS) == 4
    assert sum(task.startswith("dmc/") for task in TASKS) == 8
    assert sum(task.startswith("dmc_pixels/") for task in TASKS) == 6
    assert sum(task.startswith("metaworld/") for task in TASKS) == 8


@pytest.mark.parametrize("option", TASKS)
def test_task_builds_and_steps(option):
    env_cfg = _env_config(option)
    suite = env_suite(env_cfg["family"])
    env = make_env(
        env_cfg["family"],
        env_cfg["task"],
        seed=0,
        domain=env_cfg["domain"],
        episode_length=env_cfg["episode_length"],
        **env_cfg["options"],
    )
    steps = 2 if env_cfg["family"] == "dmc_pixels" else 5
    rollout = env.rollout(steps, break_when_any_done=False)
    observation = rollout[suite.observation_key]
    assert observation.shape == (steps, *env.observation_spec[suite.observation_key].shape)
    assert observation.dtype == (torch.uint8 if env_cfg["family"] == "dmc_pixels" else torch.float32)
    assert torch.isfinite(rollout["next", "reward"]).all()
    assert (("next", "success") in rollout.keys(True)) == suite.logs_success
    assert env_cfg["mtc"]["history_length"] <= env_cfg["episode_length"]
    env.close()
