"""The preregistered confirmation (``aggregate.py --preregistered``) and comparison.csv's exact tests."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from torchrl_mtc.analysis import aggregate, find_runs, write_confirmation
from torchrl_mtc.metrics import benjamini_hochberg, difference_interval, permutation_test

ROOT = Path(__file__).resolve().parents[1]
WALKER_STAND = ROOT / "docs" / "results" / "walker_stand"
PREREGISTERED = WALKER_STAND / "preregistered.yaml"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _write_run(root: Path, method: str, seed: int, nll: float, kept: float) -> None:
    """A run evaluated as evaluate.py writes it: its action NLL at t = 3 and 5 and an action-noise sweep
    keeping the share ``kept`` of its clean return at both perturbed levels."""
    folder = root / f"walker_stand_{method}_seed{seed}"
    folder.mkdir()
    OmegaConf.save({"env": {"name": "walker_stand"}, "algo": {"name": method}, "seed": seed}, folder / "config.yaml")
    (folder / "metrics.csv").write_text(f"frames,eval_return\n100000,{600 + seed}\n")
    labels = f"walker_stand,{method},{seed}"
    (folder / "predictability.csv").write_text(
        f"task,method,seed,horizon,nll\n{labels},3,{nll}\n{labels},5,{nll + 1}\n"
    )
    clean = 800.0 + 10 * seed
    returns = [(0.0, clean - 5), (0.0, clean + 5), (0.1, kept * clean), (0.3, kept * clean)]
    (folder / "robustness.csv").write_text(
        "task,method,seed,perturbation,level,episode,return\n"
        + "".join(f"{labels},action_noise,{level},{episode},{value}\n" for episode, (level, value) in enumerate(returns))
    )


@pytest.fixture
def campaign(tmp_path: Path) -> Path:
    """Seeds 0-2 where SAC looks better on both metrics, seeds 3-7 where MTC's NLL is lower in every
    seed (H1) and SAC keeps more under action noise in every seed (H2, the other way)."""
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed in range(8):
        new = seed >= 3
        _write_run(runs, "mtc_fast_dual", seed, nll=-20.0 - seed if new else 0.0, kept=0.80 if new else 0.70)
        _write_run(runs, "sac", seed, nll=-5.0 - seed if new else -30.0, kept=0.95 if new else 0.99)
    return runs


def test_confirmation_tests_the_preregistered_seeds_only(campaign: Path, tmp_path: Path) -> None:
    out = aggregate(campaign, out=tmp_path / "aggregate", reps=50, preregistered=PREREGISTERED)
    rows = {row["hypothesis"]: row for row in _rows(out / "confirmation.csv")}
    h1, h2 = rows["H1"], rows["H2"]
    assert h1["method_seeds"] == h1["baseline_seeds"] == "3 4 5 6 7"
    assert [float(v) for v in h1["method_values"].split()] == [-23.0, -24.0, -25.0, -26.0, -27.0]
    assert float(h1["difference"]) == pytest.approx(-15.0)
    # every new MTC seed below every new SAC seed: the most extreme of the 252 splits
    assert h1["alternative"] == "less" and h1["splits"] == "252" and h1["exact"] == "True"
    assert float(h1["p_value"]) == pytest.approx(1 / 252)
    assert float(h1["holm_p_value"]) == pytest.approx(2 / 252)
    assert h1["verdict"] == "confirmed"
    assert float(h2["method_mean"]) == pytest.approx(0.80) and float(h2["baseline_mean"]) == pytest.approx(0.95)
    assert float(h2["p_value"]) == 1.0 and h2["verdict"] == "reversed"
    table = (out / "confirmation.md").read_text()
    assert "seeds 3, 4, 5, 6, 7 of each only" in table and "| H1 | predictability_nll | horizon 3 | lower |" in table

    # the pooled comparison of all 8 seeds, with its exact, BH-adjusted tests
    comparison = [row for row in _rows(out / "comparison.csv") if row["method"] == "mtc_fast_dual"]
    nll = next(row for row in comparison if (row["metric"], row["at"]) == ("predictability_nll", "horizon 3"))
    mtc = [0.0] * 3 + [-20.0 - s for s in range(3, 8)]
    sac = [-30.0] * 3 + [-5.0 - s for s in range(3, 8)]
    interval = difference_interval(mtc, sac, 0.9)
    assert [float(nll[k]) for k in ("difference", "difference_lower", "difference_upper")] == pytest.approx(list(interval))
    assert float(nll["permutation_p"]) == pytest.approx(permutation_test(mtc, sac).p_value)
    assert nll["permutation_splits"] == "12870"
    bh = benjamini_hochberg([float(row["permutation_p"]) for row in comparison])
    assert [float(row["bh_p"]) for row in comparison] == pytest.approx(list(bh))


def test_confirmation_is_pending_while_a_seed_is_unevaluated(campaign: Path, tmp_path: Path) -> None:
    (campaign / "walker_stand_sac_seed7" / "predictability.csv").unlink()
    write_confirmation(find_runs(campaign), PREREGISTERED, tmp_path, 0.9)
    rows = {row["hypothesis"]: row for row in _rows(tmp_path / "confirmation.csv")}
    assert rows["H1"]["verdict"] == "pending"
    assert rows["H1"]["status"] == "pending: 5 and 4 of 5 seeds evaluated"
    assert rows["H1"]["baseline_seeds"] == "3 4 5 6"
    assert rows["H2"]["verdict"] == "reversed"  # its own seeds are all there


def test_a_seeds_values_are_comparison_csvs(tmp_path: Path) -> None:
    """On the committed walker_stand runs, the confirmation's per-seed values of seeds 0-2 average
    to comparison.csv's means: one definition of each metric."""
    plan = OmegaConf.load(PREREGISTERED)
    plan.seeds = [0, 1, 2]
    OmegaConf.save(plan, tmp_path / "seeds_0_2.yaml")
    write_confirmation(find_runs(WALKER_STAND / "runs"), tmp_path / "seeds_0_2.yaml", tmp_path, 0.9)
    comparison = {
        (row["metric"], row["at"]): row for row in _rows(WALKER_STAND / "comparison.csv")
        if (row["method"], row["baseline"]) == ("mtc_fast_dual", "sac")
    }
    for row in _rows(tmp_path / "confirmation.csv"):
        pooled = comparison[row["metric"], row["at"]]
        assert float(row["method_mean"]) == pytest.approx(float(pooled["mean"]), rel=1e-6)
        assert float(row["baseline_mean"]) == pytest.approx(float(pooled["baseline_mean"]), rel=1e-6)
        assert np.isclose(float(row["p_value"]), 0.05 if row["hypothesis"] == "H1" else 0.1)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda plan: plan.pop("baseline"), "has no 'baseline'"),
        (lambda plan: plan.test.update(adjustment="bonferroni"), "test.adjustment is 'bonferroni'; only 'holm'"),
        (lambda plan: plan.hypotheses[0].update(better="smaller"), "H1 has better='smaller'"),
        (lambda plan: plan.hypotheses[0].update(metric="robustness"), "a preregistered metric must be one a seed has alone"),
    ],
)
def test_a_bad_preregistration_is_refused(campaign: Path, tmp_path: Path, edit, match) -> None:
    plan = OmegaConf.to_container(OmegaConf.load(PREREGISTERED))
    plan = OmegaConf.create(plan)
    edit(plan)
    OmegaConf.save(plan, tmp_path / "bad.yaml")
    with pytest.raises(ValueError, match=match):
        write_confirmation(find_runs(campaign), tmp_path / "bad.yaml", tmp_path, 0.9)
