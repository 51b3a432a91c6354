"""Files written by older code keep working: the policy files under ``docs/results/`` load and
act, ``fixtures/run_folder_b472fd5`` (a tiny finger_spin MTC run of commit b472fd5, K = 2,
checkpointed at 300 of 300 frames with its replay dump) evaluates, resumes and trains on, and so
does ``fixtures/run_folder_sac_f902ca6`` (SAC, the same settings, from when ``algo=sac`` inherited
MTC's settings)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.test_evaluation import _recipe, _rows
from tests.test_recipe import read_metrics, run_recipe
from torchrl_mtc.training import load_policy, network_spec

ROOT = Path(__file__).resolve().parents[1]
OLD_RUN = ROOT / "tests" / "fixtures" / "run_folder_b472fd5"
OLD_SAC_RUN = ROOT / "tests" / "fixtures" / "run_folder_sac_f902ca6"
# what the collection actor wrote into the replay before the replay kept only what the loss reads
ACTOR_ONLY_ENTRIES = {"z", "z_loc", "z_scale", "loc", "scale", "action_log_prob"}


def _dumped_entries(run_dir: Path, frames: int) -> tuple[set[str], int]:
    dump = json.loads((run_dir / "checkpoints" / f"replay_{frames:012d}" / "dump.json").read_text())
    storage = dump["state"]["storage"]
    return {".".join(entry["key"]) for entry in storage["entries"]}, storage["length"]


@pytest.mark.parametrize("path", sorted((ROOT / "docs").rglob("policy.pt")), ids=str)
def test_committed_policy_files_load_and_act(path):
    actor, payload = load_policy(path)
    spec = network_spec(payload)
    shape = (spec.policy_history * spec.observation_shape[0], *spec.observation_shape[1:])
    observation = TensorDict({spec.actor_observation_key: torch.zeros(shape)}, [])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        action = actor(observation)["action"]
    low, high = torch.as_tensor(payload["action_low"]), torch.as_tensor(payload["action_high"])
    assert action.shape == low.shape and bool(((low <= action) & (action <= high)).all())


def test_an_old_policy_file_evaluates(tmp_path):
    _recipe("evaluate.py", f"run={OLD_RUN / 'policy.pt'}", "sweep=obs_noise", "levels=[0.1]", "episodes=2",
            "max_steps=20", "metrics=false", f"out={tmp_path}")
    assert [row["level"] for row in _rows(tmp_path / "robustness_obs_noise.csv")] == ["0.1", "0.1"]


def test_an_old_run_folder_resumes_and_trains_on(tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(OLD_RUN, run_dir)
    old_entries, length = _dumped_entries(run_dir, 300)
    assert length == 300 and ACTOR_ONLY_ENTRIES <= old_entries  # the fixture is what old code wrote

    run_recipe(run_dir, f"resume={run_dir}", "collector.total_frames=400")

    rows = read_metrics(run_dir)
    assert int(rows[-1]["frames"]) == 400 and float(rows[-1]["updates"]) > float(rows[0]["updates"])
    entries, length = _dumped_entries(run_dir, 400)
    assert length == 400
    assert entries == old_entries - ACTOR_ONLY_ENTRIES  # the old entries are dropped on loading
    load_policy(run_dir / "policy.pt")


def test_an_old_sac_run_folder_with_mtc_settings_resumes(tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(OLD_SAC_RUN, run_dir)
    assert "bound_weight" in (run_dir / "config.yaml").read_text()  # what algo=sac held then

    run_recipe(run_dir, f"resume={run_dir}", "collector.total_frames=400")

    rows = read_metrics(run_dir)
    assert int(rows[-1]["frames"]) == 400 and float(rows[-1]["updates"]) > float(rows[0]["updates"])
    assert "bound_weight" in (run_dir / "config.yaml").read_text()  # the run keeps its config
