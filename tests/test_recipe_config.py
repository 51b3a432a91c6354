"""The recipes on the command line: a refused value is one line and exit status 2, and a fixed
temperature stays fixed, untrained, across a resume."""

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests._factories import TINY_RECIPE_OVERRIDES
from torchrl_mtc.training import safe_load

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ROOT / "recipes" / "mtc_sac.py"
EVALUATE = ROOT / "recipes" / "evaluate.py"
ENV = {
    **{key: value for key, value in os.environ.items() if key != "HYDRA_FULL_ERROR"},
    "MUJOCO_GL": "egl",
    "RL_WARNINGS": "0",
    "OMP_NUM_THREADS": "1",
}


def run(recipe: Path, *arguments: str, env: dict[str, str] = ENV) -> subprocess.CompletedProcess:
    command = [sys.executable, str(recipe), *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)


@pytest.mark.parametrize(
    "overrides, line",
    [
        (["perturbation.mass_scale=0"], "perturbation.mass_scale=0: scale must be finite and > 0, got 0."),
        (
            ["perturbation=mass_dr", "perturbation.obs_noise_std=-1"],
            "perturbation.obs_noise_std=-1: obs_noise_std must be finite and >= 0, got -1.",
        ),
        (
            ["optim.lr=abc"],
            "optim.lr='abc' is not allowed: optim.lr must be a finite number > 0.",
        ),
        (
            ["algo=rpc_orig", "network=paper"],
            "algo='rpc_orig' trains with its own network and optim settings (algo.fixes); refused: "
            "network.latent_dim=30 (rpc_orig uses 10), network.actor_hidden=[1024, 1024] (rpc_orig uses []), "
            "network.critic_hidden=[1024, 1024] (rpc_orig uses [256, 256]). Drop these overrides.",
        ),
        (
            ["algo=rpc_orig", "algo.fixed_alpha=true"],
            "algo.fixed_alpha=True is not allowed: algo.fixed_alpha must be false: algo='rpc_orig' learns its "
            "temperature.",
        ),
        (
            ["time_estimate_updates=0"],
            "time_estimate_updates=0 is not allowed: time_estimate_updates must be an integer >= 1.",
        ),
        (["algo=mtc,sacc"], None),  # the group check before Hydra: the line names the argument
    ],
)
def test_a_refused_training_value_is_one_line_and_exit_status_2(tmp_path, overrides, line):
    run_dir = tmp_path / "run"
    result = run(TRAIN, *overrides, f"hydra.run.dir={run_dir}")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (printed,) = result.stderr.splitlines()
    assert printed == line if line is not None else printed.startswith("algo=mtc,sacc: unknown algo option 'sacc'")
    assert not run_dir.exists()


def test_hydra_full_error_still_shows_the_traceback(tmp_path):
    result = run(
        TRAIN, "perturbation.mass_scale=0", f"hydra.run.dir={tmp_path / 'run'}", env={**ENV, "HYDRA_FULL_ERROR": "1"}
    )
    assert result.returncode == 1
    assert "Traceback" in result.stderr
    assert "ValueError: perturbation.mass_scale=0: scale must be finite and > 0, got 0." in result.stderr


@pytest.mark.parametrize(
    "arguments, line",
    [
        (["run=no/such/run"], "run='no/such/run' does not exist; pass a training run folder or a policy file."),
        (["run=no/such/run", "episodes=0"], "episodes=0 is not allowed: episodes must be an integer >= 1."),
        (["run=no/such/run", "sweep=wind"], "sweep='wind' is unknown; choose one of "),
    ],
)
def test_a_refused_evaluation_value_is_one_line_and_exit_status_2(arguments, line):
    result = run(EVALUATE, *arguments)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (printed,) = result.stderr.splitlines()
    assert printed.startswith(line)


@pytest.mark.slow
def test_lz_sac_with_a_fixed_temperature_keeps_it_across_a_resume(tmp_path):
    overrides = ["algo=lz_sac", "algo.fixed_alpha=true", "eval.interval_frames=300", "checkpoint.interval_frames=300"]
    first = run(TRAIN, *TINY_RECIPE_OVERRIDES, *overrides, "collector.total_frames=300", f"hydra.run.dir={tmp_path}")
    assert first.returncode == 0, first.stderr[-4000:]
    resumed = run(TRAIN, f"resume={tmp_path}", "collector.total_frames=400")
    assert resumed.returncode == 0, resumed.stderr[-4000:]

    with open(tmp_path / "metrics.csv", newline="") as handle:
        temperatures = [float(row["beta"]) for row in csv.DictReader(handle) if row["beta"]]
    assert temperatures and all(value == pytest.approx(0.1) for value in temperatures)
    checkpoint = safe_load(sorted((tmp_path / "checkpoints").glob("checkpoint_*.pt"))[-1])
    assert checkpoint["frames"] == 400
    assert "loss_alpha" not in checkpoint["optimizers"] and "loss_qvalue" in checkpoint["optimizers"]
    assert checkpoint["loss"]["log_alpha"].item() == pytest.approx(math.log(0.1))
