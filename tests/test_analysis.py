"""The analysis library's three layers (read, compute, write), each on the committed walker_stand
runs: what it computes is what ``docs/results`` holds."""

from __future__ import annotations

import ast
import csv
import doctest
import filecmp
import importlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from torchrl_mtc import analysis

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path("docs/results")  # relative, as docs/results.md's commands name it: final_returns.csv keeps it
WALKER_STAND = RESULTS / "walker_stand"
PREREGISTERED = WALKER_STAND / "preregistered.yaml"
ACTION_NOISE = "action_noise, mean of perturbed levels"


@pytest.fixture(autouse=True)
def _at_the_repository_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)


@pytest.fixture(scope="module")
def runs() -> list[analysis.Run]:
    return analysis.find_runs(ROOT / WALKER_STAND / "runs")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


# ----------------------------------------------------------------------------- reading run folders

def test_find_runs_reads_each_runs_config_and_last_evaluation(runs: list[analysis.Run]) -> None:
    assert sorted((r.method, r.seed) for r in runs) == [
        (method, seed) for method in ("mtc_fast_dual", "mtc_noa_fast_dual", "sac") for seed in range(3)
    ]
    sac = next(r for r in runs if (r.method, r.seed) == ("sac", 0))
    evaluated = [row for row in _rows(sac.folder / "metrics.csv") if row["eval_return"]]
    assert sac.task == "walker_stand" and sac.frames == 100_000
    assert sac.final_return == float(evaluated[-1]["eval_return"])
    assert sac.evaluations == {int(row["frames"]): float(row["eval_return"]) for row in evaluated}


def test_find_runs_at_a_budget_stops_each_curve_there(capsys: pytest.CaptureFixture) -> None:
    at_50k = analysis.find_runs(WALKER_STAND / "runs", frames=50_000)
    assert len(at_50k) == 9 and {r.frames for r in at_50k} == {50_000}
    assert all(max(r.evaluations) == 50_000 for r in at_50k)
    assert analysis.find_runs(WALKER_STAND / "runs", frames=12_345) == []
    assert "no evaluation at 12345 frames yet" in capsys.readouterr().err


def test_robustness_rows_refuse_a_sweep_in_two_files(tmp_path: Path, runs: list[analysis.Run]) -> None:
    folder = tmp_path / "run"
    shutil.copytree(runs[0].folder, folder)
    rows = list(analysis.robustness_rows(analysis.find_runs(tmp_path)))
    perturbations = {row["perturbation"] for row in rows}
    assert {"action_noise", "mass", "obs_noise", "action_delay", "mass_drift"} <= perturbations
    shutil.copy(folder / "robustness_mass_drift.csv", folder / "robustness_zz.csv")
    with pytest.raises(ValueError, match="the mass_drift sweep in both robustness_mass_drift.csv and robustness_zz.csv"):
        list(analysis.robustness_rows(analysis.find_runs(tmp_path)))


def test_read_dual_logs_keeps_the_regularised_runs_logs(runs: list[analysis.Run]) -> None:
    logs = analysis.read_dual_logs([r.folder for r in runs])
    # SAC's config has an alpha_lr, but its log no bound: left out
    assert sorted({log.method for log in logs}) == ["mtc_fast_dual", "mtc_noa_fast_dual"]
    assert all(log.alpha_lr == 1e-3 and log.target_bound == -0.5 for log in logs)
    assert all(int(row["updates"]) > 0 and row["alpha"] and row["bound"] for log in logs for row in log.rows)
    early = analysis.read_dual_logs([r.folder for r in runs], frames=20_000)
    assert max(int(row["frames"]) for log in early for row in log.rows) == 20_000


def test_read_trajectory_splits_states_from_actions(runs: list[analysis.Run]) -> None:
    states, actions = analysis.read_trajectory(runs[0].folder)
    header = next(csv.reader((runs[0].folder / "trajectory.csv").open()))
    assert states.shape[1] == sum(c.startswith("state_") for c in header)
    assert actions.shape == (states.shape[0], 6)  # the walker's six joints


def test_a_paper_table_without_a_column_is_refused(tmp_path: Path) -> None:
    (tmp_path / "paper.csv").write_text("task,method,mean,ci,seeds\nwalker_stand,sac,1,1,5\n")
    with pytest.raises(ValueError, match=r"needs the columns task, method, mean, ci, seeds, steps; missing \['steps'\]"):
        analysis.read_paper_table(tmp_path / "paper.csv")


# ----------------------------------------------------------------------------- computing tables

def test_score_grid_keeps_the_tasks_every_method_has_and_each_methods_seeds_on_them() -> None:
    cells = {
        ("a", "sac"): {0: [1.0, 3.0], 1: [4.0], 2: [5.0]},
        ("a", "mtc"): {1: [6.0], 2: [7.0]},
        ("b", "sac"): {1: [8.0]},
    }
    tasks, scores, seeds = analysis.score_grid(cells)
    assert tasks == ["a"] and seeds == {"mtc": [1, 2], "sac": [0, 1, 2]} and list(scores) == ["mtc", "sac"]
    assert scores["sac"].tolist() == [[2.0], [4.0], [5.0]]


def test_final_returns_are_the_committed_results_table(runs: list[analysis.Run]) -> None:
    tasks, scores, seeds = analysis.final_return_scores(runs)
    assert seeds == {method: [0, 1, 2] for method in ("sac", "mtc_fast_dual", "mtc_noa_fast_dual")}
    rows = analysis.final_return_rows(scores, tasks, 0.9, analysis.final_frames(runs))
    committed = {row["method"]: row for row in _rows(ROOT / WALKER_STAND / "results_table.csv")}
    assert sorted(committed) == sorted(row["method"] for row in rows)
    for row in rows:
        assert str(row["mean"]) == committed[row["method"]]["mean"]
        assert str(row["ci"]) == committed[row["method"]]["ci"] and row["frames"] == "100000"


def test_a_method_with_fewer_seeds_costs_the_others_none(runs: list[analysis.Run]) -> None:
    """An ablation with 2 seeds beside 3 of the others: every table keeps each method's own seeds."""
    fewer = [r for r in runs if (r.method, r.seed) != ("mtc_noa_fast_dual", 0)]
    expected = {"mtc_fast_dual": [0, 1, 2], "sac": [0, 1, 2], "mtc_noa_fast_dual": [1, 2]}
    _, scores, seeds = analysis.final_return_scores(fewer)
    assert seeds == expected and {m: len(a) for m, a in scores.items()} == {m: len(s) for m, s in expected.items()}
    (noise,) = [s for s in analysis.robustness_sweeps(analysis.robustness_rows(fewer)) if s.perturbation == "action_noise"]
    assert noise.seeds == expected
    # the normalisation's best clean mean is SAC's, the same with or without the ablation's seed 0
    (full,) = [s for s in analysis.robustness_sweeps(analysis.robustness_rows(runs)) if s.perturbation == "action_noise"]
    np.testing.assert_array_equal(noise.scores["sac"], full.scores["sac"])
    table = analysis.compressibility_table(analysis.evaluation_rows(fewer, "compressibility.csv"))
    assert table.trajectories == {"mtc_fast_dual": 90, "sac": 90, "mtc_noa_fast_dual": 60}
    rows = analysis.comparison_rows(dict(analysis.robustness_samples(noise)), 0.9, 0.1, ("sac",))
    assert {(row["method"], row["seeds"], row["baseline_seeds"]) for row in rows} == {
        ("mtc_fast_dual", 3, 3), ("mtc_noa_fast_dual", 2, 3)}


def test_learning_curves_average_the_seeds_at_shared_frames(runs: list[analysis.Run]) -> None:
    rows, figures = analysis.learning_curves(runs, 0.9)
    frames, curves = figures["walker_stand"]
    assert frames[-1] == 100_000 and {array.shape for array in curves.values()} == {(3, len(frames))}
    last = next(row for row in rows if (row["method"], row["frames"]) == ("sac", 100_000))
    assert last["mean"] == pytest.approx(np.mean([r.final_return for r in runs if r.method == "sac"]))


def test_robustness_is_normalised_by_the_best_clean_mean(runs: list[analysis.Run]) -> None:
    sweeps = {sweep.perturbation: sweep for sweep in analysis.robustness_sweeps(analysis.robustness_rows(runs))}
    noise = sweeps["action_noise"]
    assert noise.references == [0.0] and noise.seeds == {method: [0, 1, 2] for method in noise.scores}
    # the best method's mean at the clean level is 1, every other's below it
    clean = [scores[:, 0].mean() for scores in noise.scores.values()]
    assert max(clean) == pytest.approx(1.0) and sorted(clean)[0] < 1.0
    samples = analysis.robustness_samples(noise)
    assert set(samples) == {
        *(("walker_stand", "robustness", f"action_noise {level:g}") for level in noise.levels),
        ("walker_stand", "robustness", "action_noise, mean of levels"),
        ("walker_stand", "robustness_retained", ACTION_NOISE),
    }


def test_a_seeds_retained_share_is_the_comparisons(runs: list[analysis.Run]) -> None:
    """One computation of robustness_retained: a run's own value (the confirmation's) is, bit for
    bit, its entry among the comparison's per-seed samples."""
    (noise,) = [s for s in analysis.robustness_sweeps(analysis.robustness_rows(runs)) if s.perturbation == "action_noise"]
    pooled = analysis.robustness_samples(noise)["walker_stand", "robustness_retained", ACTION_NOISE]
    for r in runs:
        assert analysis.seed_value(r, "robustness_retained", ACTION_NOISE) == pooled[r.method][noise.seeds[r.method].index(r.seed)]
    assert 0.0 < pooled["sac"].min() and pooled["sac"].max() < 1.5


def test_retained_share_averages_the_perturbed_levels_share() -> None:
    returns = {0.0: np.array([[100.0, 50.0]]), 0.1: np.array([[80.0, 50.0]]), 0.3: np.array([[40.0, 25.0]])}
    assert analysis.retained_share(returns, 0.0) == pytest.approx([np.mean([0.8, 1.0, 0.4, 0.5])])


def test_compressibility_normalises_by_the_largest_trajectory(runs: list[analysis.Run]) -> None:
    table = analysis.compressibility_table(analysis.evaluation_rows(runs, "compressibility.csv"))
    assert table.tasks == ["walker_stand"] and table.trajectories == {method: 90 for method in table.normalised}
    assert max(array.max() for array in table.normalised.values()) == 1.0
    per_seed = table.samples["walker_stand", "compressed_bytes", "mean of a seed's trajectories"]
    sac_0 = next(r for r in runs if (r.method, r.seed) == ("sac", 0))
    assert per_seed["sac"][0] == pytest.approx(analysis.seed_value(sac_0, "compressed_bytes", ""))


def test_predictability_is_the_committed_table(runs: list[analysis.Run]) -> None:
    rows, figures, samples = analysis.predictability_table(analysis.evaluation_rows(runs, "predictability.csv"), 0.9)
    committed = _rows(ROOT / WALKER_STAND / "predictability.csv")
    assert [(row["method"], str(row["horizon"]), str(row["mean_nll"])) for row in rows] == [
        (row["method"], row["horizon"], row["mean_nll"]) for row in committed
    ]
    horizons, curves = figures["walker_stand"]
    assert curves["sac"].shape == (3, len(horizons))
    assert samples["walker_stand", "predictability_nll", "horizon 3"]["sac"].shape == (3,)


def test_dual_rates_measure_kappa_and_the_first_frame_at_target(runs: list[analysis.Run]) -> None:
    logs = analysis.read_dual_logs([r.folder for r in runs])
    rates = analysis.dual_rates(logs)
    for log, rate in zip(logs, rates, strict=True):
        alpha_t = np.array([float(row["alpha"]) for row in log.rows])
        updates = np.array([int(row["updates"]) for row in log.rows])
        # alpha never above the fitted exponential, and on it at one logged row at least
        kappa = analysis.dual_rate(log)
        assert np.all(alpha_t <= log.alpha_init * np.exp(kappa * log.alpha_lr * updates) * (1 + 1e-9))
        assert 0.5 < kappa < 3.2 and rate["kappa"] == f"{kappa:.3f}"
        reached = [int(row["frames"]) for row in log.rows if float(row["bound"]) >= -0.5]
        assert rate["first_frames_at_target"] == (reached[0] if reached else "")
    rows, curves = analysis.dual_curves(logs, 0.9)
    assert sorted(curves) == ["walker_stand mtc_fast_dual", "walker_stand mtc_noa_fast_dual"]
    row = rows[-1]
    assert row["alpha_ceiling"] == pytest.approx(1e-6 * np.exp(1e-3 * row["updates"]), rel=1e-3)


def test_comparison_rows_adjust_each_family_and_read_which_way_is_better() -> None:
    samples = {
        ("t", "final_return", "last evaluation"): {"sac": np.array([1.0, 2.0, 3.0]), "mtc": np.array([11.0, 12.0, 13.0])},
        ("t", "compressed_bytes", "mean"): {"sac": np.array([1.0, 2.0, 3.0]), "mtc": np.array([11.0, 12.0, 13.0])},
    }
    rows = analysis.comparison_rows(samples, 0.9, 0.1, ("sac",))
    assert [(row["metric"], row["verdict"]) for row in rows] == [("final_return", "better"), ("compressed_bytes", "worse")]
    assert [row["bh_p"] for row in rows] == pytest.approx([row["permutation_p"] for row in rows])  # equal p: BH keeps them
    assert rows[0]["permutation_splits"] == 20 and rows[0]["difference"] == pytest.approx(10.0)


def test_confirmation_rows_on_the_committed_runs(runs: list[analysis.Run]) -> None:
    plan = analysis.read_preregistration(ROOT / PREREGISTERED)
    assert [row["verdict"] for row in analysis.confirmation_rows(runs, plan, 0.9)] == ["pending", "pending"]
    plan.seeds = [0, 1, 2]
    h1, h2 = analysis.confirmation_rows(runs, plan, 0.9)
    assert h1["method_seeds"] == "0 1 2" and h1["splits"] == 20 and h1["alternative"] == "less"
    # Holm over the two: the smaller p doubled, the larger kept where that is not smaller
    assert (h1["p_value"], h2["p_value"]) == pytest.approx((1 / 20, 2 / 20))
    assert (h1["holm_p_value"], h2["holm_p_value"]) == pytest.approx((2 / 20, 2 / 20))
    assert h1["verdict"] == h2["verdict"] == "not confirmed"


# ----------------------------------------------------------------------------- writing CSVs, markdown, figures

def test_formats_show_three_significant_digits() -> None:
    assert analysis.format_mean(0.012345, 0.0011) == "0.0123 ± 0.0011"
    assert analysis.format_interval(812.3, 700.0, 950.4) == "812 [700, 950]"


def test_writers_reproduce_the_committed_walker_stand_tables(tmp_path: Path, runs: list[analysis.Run]) -> None:
    runs = analysis.find_runs(WALKER_STAND / "runs")  # relative, as final_returns.csv names them
    tasks, scores = analysis.write_results_table(runs, tmp_path, 0.9, analysis.final_frames(runs))
    analysis.write_paper_comparison(scores, tasks, analysis.final_frames(runs), RESULTS / "paper_table1.csv", tmp_path, 0.9)
    analysis.write_learning_curves(runs, tmp_path, 0.9)
    samples = {(task, "final_return", "last evaluation"): {m: a[:, j] for m, a in scores.items()} for j, task in enumerate(tasks)}
    samples |= analysis.write_robustness(runs, tmp_path, 0.9)
    samples |= analysis.write_compressibility(runs, tmp_path, 0.9)
    samples |= analysis.write_predictability(runs, tmp_path, 0.9)
    analysis.write_comparison(samples, tmp_path, 0.9, 0.1, ("sac", "mtc_fast_dual"))
    analysis.write_confirmation(runs, PREREGISTERED, tmp_path, 0.9)
    analysis.write_dual([r.folder for r in runs], tmp_path, 0.9)
    written = sorted(path.name for path in tmp_path.iterdir())
    left_out = {"iqm.csv", "iqm.png", "performance_profiles.png", "trajectories_walker_stand.png",
                "frames_walker_stand.png", "preregistered.yaml", "runs"}
    assert written == sorted(path.name for path in WALKER_STAND.iterdir() if path.name not in left_out)
    different = [name for name in written if not filecmp.cmp(tmp_path / name, WALKER_STAND / name, shallow=False)]
    assert different == []


def test_write_dual_reproduces_docs_results_dual(tmp_path: Path) -> None:
    analysis.write_dual(analysis.run_folders(RESULTS), tmp_path, 0.9)
    names = sorted(path.name for path in tmp_path.iterdir())
    assert names == ["dual.csv", "dual.png", "dual_rates.csv"]
    assert [name for name in names if not filecmp.cmp(tmp_path / name, RESULTS / "dual" / name, shallow=False)] == []


def test_the_docstring_examples_run() -> None:
    for name in ("comparison", "runs", "tables", "writers"):
        module = importlib.import_module(f"torchrl_mtc.analysis.{name}")
        assert doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0, name
    assert doctest.testmod(analysis).failed == 0


def test_the_notebook_example_in_docs_evaluation_runs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    section = (ROOT / "docs" / "evaluation.md").read_text().split("### From a notebook", 1)[1]
    code, _, rest = section.split("```python\n", 1)[1].partition("```\n")
    printed = rest.split("```\n", 2)[1]
    exec(compile(code.replace('"/tmp/walker_stand"', repr(str(tmp_path))), "notebook", "exec"), {})
    assert capsys.readouterr().out == printed
    assert (tmp_path / "predictability.csv").read_bytes() == (ROOT / WALKER_STAND / "predictability.csv").read_bytes()


def test_only_recipes_and_tests_import_the_analysis() -> None:
    """The arrows point down: no other subpackage of torchrl_mtc imports the analysis."""
    importers = []
    for path in (ROOT / "torchrl_mtc").rglob("*.py"):
        if "analysis" in path.relative_to(ROOT / "torchrl_mtc").parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in getattr(node, "names", [])] if isinstance(node, ast.Import) else []
            if any(name.startswith("torchrl_mtc.analysis") for name in names):
                importers.append(str(path.relative_to(ROOT)))
    assert importers == []
    assert "torchrl_mtc.analysis" in (ROOT / "recipes" / "aggregate.py").read_text()

