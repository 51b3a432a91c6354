"""End-to-end runs of ``recipes/mtc_sac.py`` on real environments, at a tiny size."""

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

import torchrl_mtc
from tests._factories import TINY_RECIPE_OVERRIDES
from torchrl_mtc.analysis import find_runs
from torchrl_mtc.recipes.run_config import resolve_precision
from torchrl_mtc.training import cpu_lstm_supports_bf16, load_policy, safe_load
from torchrl_mtc.training.provenance import read_provenance

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "mtc_sac.py"
TINY = TINY_RECIPE_OVERRIDES
# tiny networks: one thread each is faster than contending for the cores
ENV = {"MUJOCO_GL": "egl", **os.environ, "RL_WARNINGS": "0", "OMP_NUM_THREADS": "1"}


def run_recipe(run_dir: Path, *overrides: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    resuming = any(o.startswith("resume=") for o in overrides)
    command = [sys.executable, str(RECIPE), *([] if resuming else [*TINY, f"hydra.run.dir={run_dir}"]), *overrides]
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=ENV, cwd=ROOT)
    if check and result.returncode != 0:
        raise AssertionError(f"recipe failed ({result.returncode}):\n{result.stderr[-4000:]}")
    return result


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def check_run_folder(run_dir: Path, frames: int, history: int) -> list[dict[str, str]]:
    assert (run_dir / "config.yaml").read_text().strip()
    rows = read_metrics(run_dir)
    logged = [int(row["frames"]) for row in rows]
    assert logged == sorted(set(logged)) and logged[-1] == frames
    assert any(row["eval_return"] for row in rows)
    assert any(row["loss_qvalue"] for row in rows)
    assert (run_dir / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    checkpoint = safe_load(sorted((run_dir / "checkpoints").glob("checkpoint_*.pt"))[-1])
    assert checkpoint["frames"] == frames
    actor, payload = load_policy(run_dir / "policy.pt")
    (observation_dim,) = payload["networks"]["observation_shape"]
    assert payload["networks"]["observation_key"] == "observation"
    observation = torch.randn(3, observation_dim)
    action = actor(TensorDict({"observation": observation}, [3]))["action"]
    assert action.shape == (3, payload["action_low"].numel()) and (action.abs() <= 1).all()
    assert history >= 1
    return rows


@pytest.mark.slow
@pytest.mark.parametrize(
    "algo, history",
    [("mtc", 3), ("mtc_noa", 3), ("rpc", 1), ("sac", 1), ("sac_encoder", 1), ("lz_sac", 50), ("spac", 20),
     ("rpc_orig", 1)],
)
def test_each_algo_trains_on_finger_spin(tmp_path, algo, history):
    overrides = [f"algo={algo}", "collector.total_frames=400", "eval.interval_frames=400",
                 "checkpoint.interval_frames=400"]
    if algo == "rpc_orig":
        overrides.append("network=rpc_orig")
    if algo in ("mtc", "mtc_noa"):
        overrides.append(f"algo.history_length={history}")
    run_recipe(tmp_path, *overrides)
    rows = check_run_folder(tmp_path, 400, history)
    bound_logged = any(row.get("bound") for row in rows)
    assert bound_logged == (algo in ("mtc", "mtc_noa", "rpc"))
    _, payload = load_policy(tmp_path / "policy.pt")
    architecture = {"rpc_orig": "rpc", "sac": "sac", "lz_sac": "sac", "spac": "sac"}.get(algo, "mtc")
    assert payload["networks"]["architecture"] == architecture
    if algo == "lz_sac":
        assert any(row["lz_bonus"] for row in rows)
    if algo == "spac":
        assert any(row["loss_prior"] for row in rows) and any(row["prior_log_prob"] for row in rows)
    if algo == "rpc_orig":
        assert any(row["kl"] for row in rows) and any(row["loss_lambda"] for row in rows)
    assert any(row["beta"] for row in rows)  # SACLoss's temperature is logged as beta too


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["curl", "sac_ae"])
def test_pixel_baselines_train_end_to_end(tmp_path, algo):
    run_recipe(
        tmp_path, f"algo={algo}", "env=dmc_pixels/finger_spin", "env.batch_size=4", "env.episode_length=50",
        "collector.init_random_frames=100", "collector.total_frames=150", "eval.interval_frames=150",
        "eval.episodes=1", "checkpoint.interval_frames=150", "logger.interval_frames=50",
    )
    rows = read_metrics(tmp_path)
    assert any(row["loss_curl" if algo == "curl" else "loss_reconstruction"] for row in rows)
    actor, payload = load_policy(tmp_path / "policy.pt")
    assert payload["networks"]["architecture"] == "sac" and payload["networks"]["observation_key"] == "pixels"


@pytest.mark.slow
def test_metaworld_task_trains_and_logs_success(tmp_path):
    run_recipe(
        tmp_path,
        "env=metaworld/drawer-open",
        "algo.history_length=2",
        "collector.total_frames=300",
        "eval.interval_frames=300",
        "checkpoint.interval_frames=300",
    )
    rows = check_run_folder(tmp_path, 300, 2)
    assert rows[-1]["eval_success"] in ("0.0", "0.5", "1.0")


def kill_after_checkpoint(run_dir: Path, frames: int, *overrides: str) -> int:
    """Starts a run, SIGKILLs it just after its checkpoint at ``frames``; returns the newest checkpoint's frames."""
    process = subprocess.Popen(
        [sys.executable, str(RECIPE), *TINY, *overrides, f"hydra.run.dir={run_dir}"],
        cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    checkpoint = run_dir / "checkpoints" / f"checkpoint_{frames:012d}.pt"
    deadline = time.time() + 240
    while not checkpoint.exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.2)
    time.sleep(0.3)  # let it get past the checkpoint, mid-way to the next one
    assert process.poll() is None, "the run finished before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    return safe_load(sorted((run_dir / "checkpoints").glob("checkpoint_*.pt"))[-1])["frames"]


@pytest.mark.slow
def test_sigkill_mid_run_resumes_from_last_checkpoint(tmp_path):
    killed_at = kill_after_checkpoint(
        tmp_path, 300, "algo.history_length=2", "collector.total_frames=900", "eval.interval_frames=900",
        "checkpoint.interval_frames=300",
    )
    assert killed_at < 900

    run_recipe(tmp_path, f"resume={tmp_path}")
    rows = check_run_folder(tmp_path, 900, 2)
    frames = [int(row["frames"]) for row in rows]
    assert frames == list(range(100, 901, 100))  # every row once, none torn
    assert all(len(row) == len(rows[0]) and None not in row.values() for row in rows)
    updates = [int(row["updates"]) for row in rows]
    assert updates == sorted(updates)  # the update counter continued


@pytest.mark.slow
def test_a_killed_pixel_run_resumes_with_its_frames_and_trains_on(tmp_path):
    pixels = ["env=dmc_pixels/finger_spin", "env.batch_size=4", "env.episode_length=50",
              "collector.init_random_frames=100", "collector.total_frames=300", "eval.interval_frames=300",
              "eval.episodes=1", "checkpoint.interval_frames=100"]
    killed_at = kill_after_checkpoint(tmp_path, 100, *pixels)
    assert killed_at < 300
    run_recipe(tmp_path, f"resume={tmp_path}")
    rows = read_metrics(tmp_path)
    assert [int(row["frames"]) for row in rows] == [100, 200, 300]
    updates = safe_load(tmp_path / "checkpoints" / "checkpoint_000000000300.pt")["updates"]
    assert updates == 300 - 100 + 1  # the dump held the frames: updates went on without a refill


@pytest.mark.slow
def test_bf16_trains_on_any_cpu_and_each_resume_records_what_it_changed(tmp_path):
    """MTC in bf16 trains here whatever this CPU's oneDNN can do; provenance.yaml says what made the run."""
    first = run_recipe(tmp_path, "algo=mtc", "algo.trained_positions=2", "precision=bf16",
                       "collector.init_random_frames=100", "collector.total_frames=200", "eval.interval_frames=200",
                       "checkpoint.interval_frames=200", "time_estimate_updates=20")
    assert first.stdout.count("time estimate: 20 updates in") == 1
    run_recipe(tmp_path, f"resume={tmp_path}", "collector.total_frames=400", "precision=auto")
    run_recipe(tmp_path, f"resume={tmp_path}")  # already finished: trains nothing, still leaves its record

    rows = read_metrics(tmp_path)
    assert [int(row["frames"]) for row in rows] == [100, 200, 300, 400]
    assert all(math.isfinite(float(row["loss_qvalue"])) for row in rows if row["loss_qvalue"])
    start, larger, plain = read_provenance(tmp_path)
    assert (start["event"], start["frame"], larger["event"], larger["frame"], plain["frame"]) == (
        "start", 0, "resume", 200, 400)
    assert start["precision"] == {"requested": "bf16", "chosen": "bf16"} and "changed" not in start
    auto = resolve_precision("auto", torch.device("cpu"))
    assert larger["precision"] == {"requested": "auto", "chosen": auto}
    expected = {"collector.total_frames": {"old": 200, "new": 400}}
    if auto != "bf16":
        expected["precision"] = {"old": "bf16", "new": auto}
    assert larger["changed"] == expected and plain["changed"] == {}
    saved = OmegaConf.load(tmp_path / "config.yaml")
    assert (saved.collector.total_frames, saved.precision, saved.resume) == (400, auto, None)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    for record in (start, larger, plain):
        assert record["code"]["version"] == torchrl_mtc.__version__ and record["code"]["commit"] == (commit or None)
        assert record["libraries"]["torch"] == torch.__version__
        assert record["hardware"]["cpu_bf16_lstm"] == cpu_lstm_supports_bf16()
    (run,) = find_runs(tmp_path)
    assert run.frames == 400  # the budget the run reached, from its metrics


def test_unknown_env_lists_the_available_ones(tmp_path):
    result = run_recipe(tmp_path, "env=dmc/finger_spn", check=False)
    assert result.returncode != 0
    assert "finger_spn" in result.stderr and "finger_spin" in result.stderr and "walker_walk" in result.stderr


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["algo.history_length=8", "env.episode_length=5"], "algo.history_length=8 is longer than an episode"),
        (["collector.frames_per_batch=7"], "is not a multiple of collector.frames_per_batch=7"),
        (["collector.num_envs=3"], "collector.total_frames=1000000 is not a multiple of collector.frames_per_batch=3: "
         "the collector reports frames in batches of that size; use collector.total_frames=999999 or "
         "collector.total_frames=1000002."),
        (["collector.num_envs=2", "collector.frames_per_batch=3"], "collector.frames_per_batch=3 is not a multiple of "
         "collector.num_envs=2: each batch holds the same number of steps of every env; use "
         "collector.frames_per_batch=2 or collector.frames_per_batch=4 (its default is num_envs)."),
        (["env.batch_size=0"], "env.batch_size=0 is not allowed: env.batch_size must be an integer >= 1"),
        (["replay.capacity=10"], "more than replay.capacity=10"),
    ],
)
def test_bad_configs_fail_before_any_work(tmp_path, overrides, message):
    run_dir = tmp_path / "run"
    result = run_recipe(run_dir, *overrides, check=False)
    assert result.returncode != 0
    assert message in result.stderr
    assert not run_dir.exists()  # no half-made run folder is left behind


@pytest.mark.slow
def test_resume_with_another_config_is_refused(tmp_path):
    run_recipe(tmp_path, "algo.history_length=2", "collector.total_frames=300", "eval.interval_frames=300",
               "checkpoint.interval_frames=300")
    result = run_recipe(tmp_path, f"resume={tmp_path}", "algo.history_length=2", "seed=5", check=False)
    assert result.returncode != 0
    assert "a resumed run keeps its configuration" in result.stderr
    assert "seed: 0 -> 5" in result.stderr and "algo.history_length:" not in result.stderr


@pytest.mark.slow
def test_parallel_envs_train_and_a_second_writer_is_refused(tmp_path):
    # collector.frames_per_batch follows collector.num_envs: one step of each env per batch
    overrides = ["algo.history_length=2", "collector.num_envs=2", "collector.total_frames=400",
                 "eval.interval_frames=400", "checkpoint.interval_frames=400"]
    run_recipe(tmp_path, *overrides)
    rows = check_run_folder(tmp_path, 400, 2)
    assert int(rows[-1]["updates"]) == 400 - 200 + 2  # two updates per two-frame batch
    from torchrl_mtc.training import RunLock

    with RunLock(tmp_path):
        result = run_recipe(tmp_path, f"resume={tmp_path}", check=False)
    assert result.returncode != 0 and "is being written by another process" in result.stderr


def test_resume_from_a_folder_without_a_run(tmp_path):
    result = run_recipe(tmp_path, f"resume={tmp_path}", check=False)
    assert result.returncode != 0
    assert "is not a training run folder" in result.stderr


@pytest.mark.slow
def test_pixel_task_trains_end_to_end(tmp_path):
    run_recipe(
        tmp_path,
        "env=dmc_pixels/finger_spin",
        "env.batch_size=4",
        "env.episode_length=50",
        "collector.init_random_frames=100",
        "collector.total_frames=200",
        "eval.interval_frames=200",
        "eval.episodes=1",
        "checkpoint.interval_frames=200",
    )
    rows = read_metrics(tmp_path)
    assert [int(row["frames"]) for row in rows] == [100, 200] and rows[-1]["eval_return"]
    assert rows[-1]["bound"] and float(rows[-1]["updates"]) > 0
    actor, payload = load_policy(tmp_path / "policy.pt")
    assert payload["networks"]["observation_shape"] == [9, 84, 84]
    assert payload["networks"]["pixel_trunk"] == {"feature_dim": 50, "num_conv_layers": 4, "num_filters": 32}
    pixels = torch.randint(0, 256, (2, 9, 84, 84), dtype=torch.uint8)
    action_dim = payload["action_low"].numel()
    assert actor(TensorDict({"pixels": pixels}, [2]))["action"].shape == (2, action_dim) == (2, 2)


def start_recipe(run_dir: Path, console: Path, *overrides: str) -> tuple[subprocess.Popen, str]:
    """Starts a tiny run in its own process group (as a terminal's foreground job), stderr to
    ``console``; returns the process and the first line it printed."""
    process = subprocess.Popen(
        [sys.executable, str(RECIPE), *TINY, *overrides, f"hydra.run.dir={run_dir}"],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=console.open("w"), text=True, start_new_session=True,
    )
    return process, process.stdout.readline().rstrip("\n")


def wait_for_row(process: subprocess.Popen, run_dir: Path, frames: int) -> None:
    deadline = time.time() + 240
    while time.time() < deadline and process.poll() is None:
        if (run_dir / "metrics.csv").exists() and any(int(row["frames"]) >= frames for row in read_metrics(run_dir)):
            return
        time.sleep(0.2)
    raise AssertionError(f"no metrics row at frame {frames} (exit status {process.poll()})")


@pytest.mark.slow
def test_ctrl_c_checkpoints_says_how_to_resume_and_the_resume_loses_no_row(tmp_path):
    run_dir, console = tmp_path / "run", tmp_path / "stderr.txt"
    process, first = start_recipe(run_dir, console, "algo.history_length=2", "collector.num_envs=2",
                                  "collector.total_frames=1000", "eval.interval_frames=1000",
                                  "checkpoint.interval_frames=1000")
    assert first == f"run folder: {run_dir}"
    wait_for_row(process, run_dir, 400)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C does: the recipe and its env workers
    stdout, _ = process.communicate(timeout=120)
    assert process.returncode == 130
    (line,) = [line for line in stdout.splitlines() if line.startswith("interrupted")]
    frames = int(line.split()[3].rstrip(";"))
    assert line == f"interrupted at frame {frames}; resume with: python recipes/mtc_sac.py resume={run_dir}"
    assert 400 <= frames < 1000
    printed = stdout + console.read_text()
    assert "Traceback" not in printed and "KeyboardInterrupt" not in printed
    assert safe_load(run_dir / "checkpoints" / f"checkpoint_{frames:012d}.pt")["frames"] == frames

    run_recipe(run_dir, f"resume={run_dir}")
    rows = check_run_folder(run_dir, 1000, 2)
    assert [int(row["frames"]) for row in rows] == list(range(100, 1001, 100))  # each row once
    updates = [int(row["updates"]) for row in rows]
    assert updates == sorted(updates) and updates[-1] == 1000 - 200 + 2


@pytest.mark.slow
def test_a_second_sigterm_exits_at_once_and_the_run_resumes(tmp_path):
    run_dir, console = tmp_path / "run", tmp_path / "stderr.txt"
    process, _ = start_recipe(run_dir, console, "algo.history_length=2", "collector.total_frames=600",
                              "eval.interval_frames=600", "checkpoint.interval_frames=200")
    wait_for_row(process, run_dir, 300)
    process.send_signal(signal.SIGTERM)
    process.send_signal(signal.SIGTERM)
    stdout, _ = process.communicate(timeout=60)
    assert process.returncode == 143
    assert "Traceback" not in stdout + console.read_text()
    (line,) = [line for line in stdout.splitlines() if line.startswith("interrupted")]
    assert f"resume with: python recipes/mtc_sac.py resume={run_dir}" in line
    run_recipe(run_dir, f"resume={run_dir}")
    assert [int(row["frames"]) for row in read_metrics(run_dir)] == list(range(100, 601, 100))


def test_the_first_line_names_the_run_folder_whose_log_holds_the_console(tmp_path):
    overrides = ["algo.history_length=2", "collector.total_frames=300", "eval.interval_frames=300",
                 "checkpoint.interval_frames=300", "time_estimate_updates=20"]
    first = run_recipe(tmp_path / "run", *overrides)
    run_dir = Path(first.stdout.splitlines()[0].removeprefix("run folder: "))
    assert run_dir == tmp_path / "run"
    resumed = run_recipe(run_dir, f"resume={run_dir}")  # finished already: it adds its lines all the same
    logged = [line.split(" INFO ", 1)[1] for line in (run_dir / "mtc_sac.log").read_text().splitlines()
              if " INFO " in line]
    # the console's lines but TorchRL's own (its logger writes to the console alone)
    console = [line for result in (first, resumed) for line in result.stdout.splitlines() if "[torchrl]" not in line]
    assert logged == console
    assert console[0] == console[-1] == f"run folder: {run_dir}"
    assert console.count(f"run folder: {run_dir}") == 4  # at the start and the end of both
    assert sum(line.startswith("time estimate: 20 updates in") for line in console) == 1


@pytest.mark.slow
def test_tensorboard_tags_are_grouped_and_metrics_keep_their_columns(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_recipe(tmp_path, "algo.history_length=2", "collector.total_frames=300", "eval.interval_frames=300",
               "checkpoint.interval_frames=300", "logger=tensorboard")
    (events,) = {path.parent for path in tmp_path.rglob("events.out.tfevents.*")}
    tags = set(EventAccumulator(str(events)).Reload().Tags()["scalars"])
    assert {"eval/return", "eval/return_std", "train/return", "train/fps", "loss/qvalue", "loss/actor",
            "dual/alpha", "dual/beta", "dual/bound"} <= tags
    assert all(tag.split("/")[0] in ("train", "eval", "loss", "dual") for tag in tags)
    columns = read_metrics(tmp_path)[0].keys()
    assert {"eval_return", "train_return", "loss_qvalue", "alpha", "beta", "bound"} <= set(columns)
