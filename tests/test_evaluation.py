"""Robustness sweeps, the evaluation recipe, the aggregation recipe and launcher sweeps, on real envs."""

from __future__ import annotations

import csv
import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from tests._factories import TINY_RECIPE_OVERRIDES
from torchrl_mtc.analysis import aggregate, write_comparison
from torchrl_mtc.envs import METAWORLD_SWEEPS, PAPER_SWEEPS, env_suite, make_env
from torchrl_mtc.evaluation import (
    collect_trajectories,
    make_batched_env,
    read_video_frames,
    robustness_sweep,
)
from torchrl_mtc.metrics import mean_confidence_interval
from torchrl_mtc.recipes.evaluate_utils import (
    check_observation,
    check_settings,
    load_run,
    make_env_fn,
    sweep_names,
)

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ROOT / "recipes"
TINY = [
    *TINY_RECIPE_OVERRIDES,
    "algo.history_length=2",
    "collector.total_frames=300",
    "eval.interval_frames=300",
    "checkpoint.interval_frames=300",
]
ENV = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}


def _recipe(name: str, *arguments: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(RECIPES / name), *arguments],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if check and result.returncode != 0:
        raise AssertionError(f"{name} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _constant_policy(value: float, action_dim: int = 2):
    def policy(tensordict):
        action = torch.full((*tensordict.batch_size, action_dim), value)
        return tensordict.set("action", action)

    return policy


def _finger_env_fn(perturbation: dict, episode_length: int = 20):
    return make_env(
        "dmc", "spin", domain="finger", episode_length=episode_length, perturbation=perturbation
    )


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny finger_spin run folder (config.yaml, metrics.csv, checkpoints/, policy.pt)."""
    folder = tmp_path_factory.mktemp("runs") / "finger_spin"
    _recipe("mtc_sac.py", *TINY, f"hydra.run.dir={folder}")
    return folder


# ----------------------------------------------------------------------------- library
def test_paper_sweeps_hold_the_paper_levels() -> None:
    assert PAPER_SWEEPS["obs_noise"].levels == (0.0, 0.02, 0.04, 0.06, 0.08, 0.1)
    assert PAPER_SWEEPS["mass"].levels == (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75)
    assert max(METAWORLD_SWEEPS["action_noise"].levels) == 2.0
    assert PAPER_SWEEPS["mass"].perturbation(1.0) == {}
    assert PAPER_SWEEPS["action_noise"].perturbation(0.3, {"distractor_dim": 4}) == {
        "distractor_dim": 4,
        "action_noise_std": 0.3,
    }
    with pytest.raises(ValueError, match="unknown sweep 'wind'.*obs_noise"):
        env_suite("dmc").sweep("wind")
    assert env_suite("metaworld").sweep("action_noise") is METAWORLD_SWEEPS["action_noise"]


def _walker_env_fn(perturbation: dict):
    return make_env("dmc", "stand", domain="walker", episode_length=20, perturbation=perturbation)


def test_robustness_sweep_rounds_seeding_and_perturbation() -> None:
    policy = _constant_policy(0.5, action_dim=6)
    arguments = {"levels": [0.25, 1.0], "episodes": 3, "max_steps": 20, "workers": 2}
    rows = robustness_sweep(policy, _walker_env_fn, "mass", **arguments)
    assert [(row["level"], row["episode"]) for row in rows] == [(0.25, i) for i in range(3)] + [
        (1.0, i) for i in range(3)
    ]
    again = robustness_sweep(policy, _walker_env_fn, "mass", **arguments)
    assert [row["return"] for row in rows] == [row["return"] for row in again]
    light, normal = rows[0]["return"], rows[3]["return"]
    assert light != normal  # a lighter walker falls otherwise
    assert rows[0]["return"] != rows[1]["return"]  # each episode starts elsewhere


def test_robustness_sweep_rejects_a_level_the_policy_cannot_observe() -> None:
    with pytest.raises(ValueError, match=r"distractors=4 .*shape \[13\].*takes \[9\]"):
        robustness_sweep(
            _constant_policy(0.0),
            _finger_env_fn,
            "distractors",
            levels=[4],
            episodes=1,
            max_steps=5,
            observation_shape=[9],
        )


def test_metaworld_sweep_reports_success() -> None:
    def env_fn(perturbation):
        return make_env("metaworld", "drawer-open-v3", episode_length=10, perturbation=perturbation)

    policy = lambda td: td.set("action", torch.zeros(*td.batch_size, 4))  # noqa: E731
    rows = robustness_sweep(
        policy, env_fn, METAWORLD_SWEEPS["action_noise"], levels=[2.0], episodes=2, max_steps=10
    )
    assert len(rows) == 2
    assert all(row["success"] in (0.0, 1.0) for row in rows)


def test_collect_trajectories_shapes_and_determinism() -> None:
    env = make_batched_env(functools.partial(_finger_env_fn, {}, 15), 2)
    env.set_seed(3)
    first = collect_trajectories(_constant_policy(0.5), env, episodes=3, steps=12)
    env.set_seed(3)
    second = collect_trajectories(_constant_policy(0.5), env, episodes=3, steps=12)
    env.close()
    assert first.states.shape == (3, 12, 9) and first.actions.shape == (3, 12, 2)
    assert (first.actions == 0.5).all()
    assert (first.states == second.states).all()
    assert not (first.states[0] == first.states[1]).all()  # each sub-env starts elsewhere


# ----------------------------------------------------------------------------- evaluate.py
@pytest.mark.slow
@pytest.mark.parametrize(
    ("sweep", "levels"),
    [
        ("obs_noise", "[0.0,0.1]"),
        ("action_noise", "[0.0,0.5]"),
        ("mass", "[0.5,1.0]"),
        ("distractors", None),
    ],
)
def test_evaluate_each_sweep(
    trained_run: Path, tmp_path: Path, sweep: str, levels: str | None
) -> None:
    metrics = sweep == "mass"
    arguments = [
        f"run={trained_run}",
        f"sweep={sweep}",
        "episodes=2",
        "max_steps=20",
        f"out={tmp_path}",
        f"metrics={str(metrics).lower()}",
        "trajectories=3",
        "horizons=[3,5]",
        "predictor_epochs=2",
    ]
    video = sweep == "obs_noise"
    paper_sweeps = tmp_path / "robustness.csv"  # an earlier evaluate.py sweep=all
    paper_sweeps.write_text("task,method,seed,perturbation,level,episode,return\n")
    _recipe("evaluate.py", *arguments, f"video={str(video).lower()}", *([f"levels={levels}"] if levels else []))
    assert paper_sweeps.read_text() == "task,method,seed,perturbation,level,episode,return\n"  # kept
    rows = _rows(tmp_path / f"robustness_{sweep}.csv")
    expected_levels = [float(v) for v in levels.strip("[]").split(",")] if levels else [0.0]
    assert [float(row["level"]) for row in rows] == [
        level for level in expected_levels for _ in range(2)
    ]
    assert {(row["task"], row["method"], row["seed"], row["perturbation"]) for row in rows} == {
        ("finger_spin", "mtc", "0", sweep)
    }
    assert (tmp_path / f"robustness_{sweep}.png").stat().st_size > 0
    assert (tmp_path / "compressibility.csv").exists() == metrics
    if video:
        import imageio.v2 as imageio

        reader = imageio.get_reader(tmp_path / "episode.mp4")
        frames = [frame for frame in reader]
        assert 2 <= len(frames) <= 21 and frames[0].shape == (240, 320, 3)
        assert frames[0].std() > 0  # a rendered scene, not a blank frame
    if metrics:
        assert len(_rows(tmp_path / "compressibility.csv")) == 3
        assert [row["horizon"] for row in _rows(tmp_path / "predictability.csv")] == ["3", "5"]
        assert (tmp_path / "trajectories.png").stat().st_size > 0
        trajectory = _rows(tmp_path / "trajectory.csv")
        assert [int(row["step"]) for row in trajectory] == list(range(20))
        assert sum(key.startswith("state_") for key in trajectory[0]) == 9  # finger spin
        assert sum(key.startswith("action_") for key in trajectory[0]) == 2
        assert all(-1.0 <= float(row["action_0"]) <= 1.0 for row in trajectory)


@pytest.mark.slow
def test_evaluate_from_checkpoint_matches_policy_file(trained_run: Path, tmp_path: Path) -> None:
    from_checkpoint = tmp_path / "checkpoint_only"
    from_checkpoint.mkdir()
    for name in ("config.yaml", "checkpoints"):
        os.symlink(trained_run / name, from_checkpoint / name)
    common = ["sweep=obs_noise", "levels=[0.1]", "episodes=2", "max_steps=20", "metrics=false"]
    _recipe("evaluate.py", f"run={trained_run}/policy.pt", f"out={tmp_path / 'policy'}", *common)
    _recipe("evaluate.py", f"run={from_checkpoint}", *common)
    returns = [row["return"] for row in _rows(tmp_path / "policy" / "robustness_obs_noise.csv")]
    assert returns == [row["return"] for row in _rows(from_checkpoint / "robustness_obs_noise.csv")]


def test_evaluate_rejects_bad_inputs(trained_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"sweep='wind' is unknown.*'mass'.*'all'"):
        sweep_names("wind")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no policy.pt and no readable checkpoints"):
        load_run(str(tmp_path / "empty"))

    wrong = tmp_path / "wrong_task"
    wrong.mkdir()
    config = OmegaConf.load(trained_run / "config.yaml")
    config.env = {
        "name": "drawer-open",
        "family": "metaworld",
        "domain": None,
        "task": "drawer-open-v3",
        "episode_length": 10,
        "options": {},
    }
    OmegaConf.save(config, wrong / "config.yaml")
    os.symlink(trained_run / "policy.pt", wrong / "policy.pt")
    run = load_run(str(wrong))
    assert run.observation_keys == ("position", "velocity", "touch")  # recorded by training: dm_control's order
    env = make_env_fn(run, 10)({})
    with pytest.raises(
        ValueError,
        match=r"trained on finger_spin\) takes 'observation' of shape \[9\], but metaworld task "
        r"drawer-open observes shape \[39\]",
    ):
        check_observation(run, env)
    env.close()
    settings = OmegaConf.load(ROOT / "configs" / "evaluate.yaml")
    settings.run = str(trained_run)
    for key, value in (("episodes", 0), ("trajectories", -1), ("workers", 0)):
        bad = settings.copy()
        bad[key] = value
        with pytest.raises(ValueError, match=f"{key}={value} is not allowed"):
            check_settings(bad)


@pytest.mark.slow
def test_evaluate_cli_reports_unknown_sweep(trained_run: Path) -> None:
    result = _recipe("evaluate.py", f"run={trained_run}", "sweep=wind", check=False)
    assert result.returncode != 0
    assert (
        "sweep='wind' is unknown; choose one of ['obs_noise', 'action_noise', 'mass', 'distractors', 'action_delay', 'obs_delay', 'obs_dropped', 'action_dropped', 'obs_stuck', 'action_stuck', 'action_repeated', 'mass_drift', 'all']"
        in (result.stderr)
    )


# ----------------------------------------------------------------------------- sweeps and aggregate.py
@pytest.mark.slow
def test_submitit_local_multirun_then_aggregate(tmp_path: Path) -> None:
    sweep_dir = tmp_path / "multirun"
    _recipe(
        "mtc_sac.py",
        "-m",
        "hydra/launcher=submitit_local",
        f"hydra.sweep.dir={sweep_dir}",
        *TINY,
        "seed=0,1",
    )
    runs = sorted(path.name for path in sweep_dir.iterdir() if (path / "policy.pt").exists())
    assert runs == ["0_finger_spin_mtc_seed0", "1_finger_spin_mtc_seed1"]

    # the whole sweep continues to a larger budget, each run in its own folder
    _recipe(
        "mtc_sac.py",
        "-m",
        "hydra/launcher=submitit_local",
        f"hydra.sweep.dir={tmp_path / 'resumed'}",
        "resume=" + ",".join(str(sweep_dir / run) for run in runs),
        "collector.total_frames=400",
    )
    for run in runs:
        rows = _rows(sweep_dir / run / "metrics.csv")
        assert [int(row["frames"]) for row in rows if row["eval_return"]] == [300, 400]

    result = _recipe("aggregate.py", str(sweep_dir), "--reps", "200")
    out = sweep_dir / "aggregate"
    assert str(out) in result.stdout
    final = _rows(out / "final_returns.csv")
    assert sorted((row["task"], row["method"], row["seed"]) for row in final) == [
        ("finger_spin", "mtc", "0"),
        ("finger_spin", "mtc", "1"),
    ]
    assert {row["frames"] for row in final} == {"400"}
    table = (out / "results_table.md").read_text().splitlines()
    assert table[0] == "| Task | mtc |"
    assert table[2].startswith("| finger_spin | ") and "±" in table[2]


def test_aggregate_figures_from_evaluated_runs(tmp_path: Path) -> None:
    import imageio.v2 as imageio

    for method, quality in (("lz_sac", 0.8), ("mtc", 1.0)):
        for seed in (0, 1, 2):
            folder = tmp_path / f"{method}_{seed}"
            folder.mkdir()
            OmegaConf.save(
                {"env": {"name": "walker_stand"}, "algo": {"name": method}, "seed": seed},
                folder / "config.yaml",
            )
            (folder / "metrics.csv").write_text(
                f"frames,eval_return\n100,{100 * quality + seed}\n150,\n200,{900 * quality + seed}\n"
            )
            (folder / "predictability.csv").write_text(
                "task,method,seed,horizon,nll\n"
                + "".join(f"walker_stand,{method},{seed},{h},{h / quality + seed}\n" for h in (3, 5))
            )
            if seed == 0:
                (folder / "trajectory.csv").write_text(
                    "task,method,seed,step,state_0,state_1,action_0\n"
                    + "".join(f"walker_stand,{method},0,{t},{t * quality},{-t},{quality}\n" for t in range(5))
                )
                imageio.mimwrite(
                    folder / "episode.mp4",
                    [np.full((32, 48, 3), 40 * t, np.uint8) for t in range(6)],
                    fps=5,
                    macro_block_size=8,
                )
            labels = f"walker_stand,{method},{seed}"
            robustness = ["task,method,seed,perturbation,level,episode,return"]
            robustness += [
                f"{labels},mass,{level},{episode},{quality * (1000 - 400 * abs(level - 1)) + episode}"
                for level in (0.5, 1.0)
                for episode in range(2)
            ]
            (folder / "robustness.csv").write_text("\n".join(robustness) + "\n")
            sizes = ["task,method,seed,trajectory,steps,compressed_bytes"]
            sizes += [f"{labels},{i},1000,{int(1000 / quality) + i}" for i in range(3)]
            (folder / "compressibility.csv").write_text("\n".join(sizes) + "\n")

    paper = tmp_path / "paper.csv"
    paper.write_text("task,method,mean,ci,seeds,steps\nwalker_stand,mtc,983,2,20,1000000\n")
    out = aggregate(
        tmp_path, reps=200, paper=paper, frame_steps=(0, 5), trajectory_steps=4, baselines=("lz_sac",)
    )
    assert (out / "results_table.md").read_text().splitlines()[0] == "| Task | mtc | lz_sac |"  # the paper's order, not alphabetical
    for name in (
        "results_table.md",
        "iqm.png",
        "performance_profiles.png",
        "robustness_mass.png",
        "compressibility.png",
        "learning_curves_walker_stand.png",
        "predictability_walker_stand.png",
        "trajectories_walker_stand.png",
        "frames_walker_stand.png",
    ):
        assert (out / name).stat().st_size > 0, name
    assert {row["frames"] for row in _rows(out / "results_table.csv")} == {"200"}
    curve = {
        (row["method"], int(row["frames"])): (float(row["mean"]), float(row["ci"]))
        for row in _rows(out / "learning_curves.csv")
    }
    assert sorted(curve) == [("lz_sac", 100), ("lz_sac", 200), ("mtc", 100), ("mtc", 200)]
    assert curve["mtc", 200][0] == pytest.approx(901.0)
    assert curve["mtc", 200][1] == pytest.approx(mean_confidence_interval([900.0, 901.0, 902.0])[1])
    nll = {(row["method"], row["horizon"]): float(row["mean_nll"]) for row in _rows(out / "predictability.csv")}
    assert nll["mtc", "5"] == pytest.approx(6.0) and nll["lz_sac", "3"] == pytest.approx(3 / 0.8 + 1)
    comparison = {row["method"]: row for row in _rows(out / "paper_comparison.csv")}
    assert comparison["mtc"]["paper_mean"] == "983" and comparison["lz_sac"]["paper_mean"] == ""
    assert float(comparison["mtc"]["mean"]) == pytest.approx(901.0)
    assert "| walker_stand | mtc | 901.0 ± " in (out / "paper_comparison.md").read_text()
    with pytest.raises(ValueError, match=r"has 6 frames: no frame at steps \[9\]"):
        read_video_frames(tmp_path / "mtc_0" / "episode.mp4", [0, 9])
    at_100 = aggregate(tmp_path, out=tmp_path / "at_100", reps=200, frames=100)
    assert {float(row["final_return"]) for row in _rows(at_100 / "final_returns.csv")} == {
        80.0, 81.0, 82.0, 100.0, 101.0, 102.0
    }
    assert not (at_100 / "robustness.csv").exists()  # evaluate.py's files belong to the latest policy
    with pytest.raises(ValueError, match="holds no training run evaluated at 150 frames"):
        aggregate(tmp_path, out=tmp_path / "at_150", reps=200, frames=150)
    paper.write_text("task,method,mean\nwalker_stand,mtc,983\n")
    with pytest.raises(ValueError, match=r"missing \['ci', 'seeds', 'steps'\]"):
        aggregate(tmp_path, reps=200, paper=paper)
    iqm = {row["method"]: float(row["iqm"]) for row in _rows(out / "iqm.csv")}
    assert iqm["mtc"] == pytest.approx(1.0, abs=0.01) and iqm["lz_sac"] < 0.9
    curves = {
        (row["method"], float(row["level"])): float(row["mean"])
        for row in _rows(out / "robustness.csv")
    }
    assert curves["mtc", 1.0] == pytest.approx(1.0) and curves["lz_sac", 1.0] == pytest.approx(
        0.8, abs=0.01
    )
    assert curves["mtc", 0.5] == pytest.approx(0.8, abs=0.01)
    sizes = {row["method"]: float(row["mean"]) for row in _rows(out / "compressibility.csv")}
    assert sizes["mtc"] < sizes["lz_sac"] <= 1.0
    assert {row["perturbation"] for row in _rows(out / "robustness.csv")} == {"mass"}
    verdicts = {(row["metric"], row["at"]): row for row in _rows(out / "comparison.csv")}
    assert {row["method"] for row in verdicts.values()} == {"mtc"}
    final = verdicts["final_return", "last evaluation"]
    assert float(final["mean"]) == pytest.approx(901.0) and float(final["baseline_mean"]) == pytest.approx(721.0)
    assert final["verdict"] == "better" and final["intervals_separate"] == "True"
    assert verdicts["compressed_bytes", "mean of a seed's trajectories"]["verdict"] == "better"  # smaller
    assert verdicts["robustness", "mass, mean of levels"]["verdict"] == "better"
    # at mass 0.5 mtc keeps (800 + 0.5) / (1000 + 0.5) of its clean return, lz_sac (640 + 0.5) / (800 + 0.5)
    retained = verdicts["robustness_retained", "mass, mean of perturbed levels"]
    assert float(retained["mean"]) == pytest.approx(800.5 / 1000.5)
    assert float(retained["baseline_mean"]) == pytest.approx(640.5 / 800.5)
    assert retained["verdict"] == "worse"  # the higher return, yet the smaller share of it kept
    # every seed of both methods has the same spread; the horizon-3 gap (0.75) is within it
    assert verdicts["predictability_nll", "horizon 3"]["verdict"] == "nothing separates"
    assert "| walker_stand | final_return | last evaluation | higher | mtc: 901 ± 2 (3) | lz_sac: 721 ± 2 (3) |" in (
        out / "comparison.md"
    ).read_text()

    # a sweep evaluated later (evaluate.py sweep=action_delay) joins the run's paper sweeps, normalised
    # by its clean level (delay 0) even where a delay scores higher
    for folder in sorted(tmp_path.glob("*_[0-9]")):
        method, seed = folder.name.rsplit("_", 1)
        (folder / "robustness_action_delay.csv").write_text(
            "task,method,seed,perturbation,level,episode,return\n"
            + "".join(f"walker_stand,{method},{seed},action_delay,{level},0,{900 + 50 * level + int(seed)}\n" for level in (0, 3))
        )
    # both methods as baselines: the pair is compared once, against the first
    with_delay = aggregate(
        tmp_path, out=tmp_path / "with_delay", reps=200, frame_steps=(0, 5), baselines=("lz_sac", "mtc")
    )
    assert {(row["method"], row["baseline"]) for row in _rows(with_delay / "comparison.csv")} == {("mtc", "lz_sac")}
    assert {row["perturbation"] for row in _rows(with_delay / "robustness.csv")} == {"mass", "action_delay"}
    assert (with_delay / "robustness_action_delay.png").stat().st_size > 0
    delay = {
        (row["method"], float(row["level"])): float(row["mean"])
        for row in _rows(with_delay / "robustness.csv")
        if row["perturbation"] == "action_delay"
    }
    assert delay["mtc", 0.0] == pytest.approx(1.0) and delay["mtc", 3.0] == pytest.approx(1051 / 901)
    kept = {(row["metric"], row["at"]): row for row in _rows(with_delay / "comparison.csv")}[
        "robustness_retained", "action_delay, mean of perturbed levels"
    ]
    assert float(kept["mean"]) == pytest.approx(np.mean([(1050 + s) / (900 + s) for s in range(3)]))
    (tmp_path / "mtc_0" / "robustness_mass.csv").write_text((tmp_path / "mtc_0" / "robustness.csv").read_text())
    with pytest.raises(ValueError, match="has the mass sweep in both robustness.csv and robustness_mass.csv"):
        aggregate(tmp_path, out=tmp_path / "twice", reps=200)
    with pytest.raises(ValueError, match=r"--baseline \['mtc_noa'\]: no run under .* has that method; their methods are \['mtc', 'lz_sac'\]"):
        aggregate(tmp_path, out=tmp_path / "no_such_baseline", reps=200, baselines=("lz_sac", "mtc_noa"))


def test_comparison_sets_an_ablation_against_each_baseline(tmp_path: Path) -> None:
    returns = {"sac": [500.0, 520.0, 510.0], "mtc": [800.0, 810.0, 790.0], "mtc_noa": [805.0, 600.0, 900.0]}
    write_comparison(
        {("walker_stand", "final_return", "last evaluation"): returns}, tmp_path, 0.9, 0.1, ("sac", "mtc")
    )
    rows = {(row["method"], row["baseline"]): row for row in _rows(tmp_path / "comparison.csv")}
    assert sorted(rows) == [("mtc", "sac"), ("mtc_noa", "mtc"), ("mtc_noa", "sac")]  # not sac against mtc again
    assert rows["mtc", "sac"]["verdict"] == "better"
    assert float(rows["mtc_noa", "mtc"]["baseline_mean"]) == pytest.approx(800.0)
    assert rows["mtc_noa", "mtc"]["verdict"] == "nothing separates"
    assert "| mtc_noa: 768 ± " in (tmp_path / "comparison.md").read_text()


def test_aggregate_shows_the_dual_of_each_schedule(tmp_path: Path) -> None:
    schedules = {"mtc": 1e-4, "mtc_fast_dual": 1e-3, "mtc_noa_fast_dual": 1e-3}
    for method, alpha_lr in schedules.items():
        for seed in (0,) if method == "mtc_noa_fast_dual" else (0, 1):  # a method that has just begun
            folder = tmp_path / f"{method}_{seed}"
            folder.mkdir()
            algo = {"name": method, "alpha_init": 1e-6, "alpha_lr": alpha_lr, "target_bound": -7.0}
            OmegaConf.save({"env": {"name": "walker_stand"}, "algo": algo, "seed": seed}, folder / "config.yaml")
            lines = ["frames,updates,eval_return,alpha,bound"]
            for frames in (2000, 3000, 4000):
                updates = frames - 1000
                # the fast dual's bound reaches I_p at 3000 frames; the paper schedule's never does
                bound = -7.0 + seed if method == "mtc_fast_dual" and frames >= 3000 else -30.0 - seed
                alpha = 1e-6 * np.exp(alpha_lr * updates * (1.0 if seed == 0 else 0.5))
                # the dual reads the training logs: a run not yet evaluated counts too
                evaluated = "" if (method, seed) == ("mtc_fast_dual", 1) else 100 + seed
                lines.append(f"{frames},{updates},{evaluated},{alpha},{bound}")
            (folder / "metrics.csv").write_text("\n".join(lines) + "\n")
    out = aggregate(tmp_path, reps=50)
    assert (out / "dual.png").stat().st_size > 0
    rates = {(row["method"], row["seed"]): row for row in _rows(out / "dual_rates.csv")}
    assert float(rates["mtc", "0"]["kappa"]) == pytest.approx(1.0, abs=1e-3)
    assert float(rates["mtc_fast_dual", "1"]["kappa"]) == pytest.approx(0.5, abs=1e-3)
    assert rates["mtc_fast_dual", "0"]["first_frames_at_target"] == "3000"
    assert rates["mtc", "0"]["first_frames_at_target"] == ""
    dual = {(row["method"], int(row["frames"])): row for row in _rows(out / "dual.csv")}
    assert sorted(dual) == [(m, f) for m in ("mtc", "mtc_fast_dual") for f in (2000, 3000, 4000)]
    assert ("mtc_noa_fast_dual", "0") in rates  # one seed: its rate, but no interval
    row = dual["mtc_fast_dual", 4000]
    assert float(row["alpha_ceiling"]) == pytest.approx(1e-6 * np.exp(1e-3 * 3000))
    assert float(row["bound_mean"]) == pytest.approx(-6.5) and row["seeds"] == "2"
    dual_only = aggregate(tmp_path, out=tmp_path / "dual", dual_only=True)
    assert sorted(path.name for path in dual_only.iterdir()) == ["dual.csv", "dual.png", "dual_rates.csv"]
