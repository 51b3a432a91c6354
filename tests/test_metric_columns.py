"""A run's ``metrics.csv`` holds the columns of its preset's loss, and a run folder whose header
lacks a column that the code now writes resumes: the header grows, the old rows leave it empty."""

from __future__ import annotations

import csv
import filecmp
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_old_run_folder import OLD_RUN, OLD_SAC_RUN
from tests.test_recipe import ENV, ROOT, read_metrics, run_recipe
from torchrl_mtc.training import RUN_COLUMNS

WALKER_STAND = ROOT / "docs" / "results" / "walker_stand"

MTC_COLUMNS = (
    "loss_qvalue", "loss_actor", "loss_predictor", "loss_tc_alpha", "loss_entropy", "bound", "bound_state",
    "bound_action", "alpha", "beta", "entropy", "q_value", "q_target", "predictor_nll", "q_target_std",
)
SAC_COLUMNS = ("loss_actor", "loss_qvalue", "loss_entropy", "beta", "entropy")


def _header(path: Path) -> list[str]:
    with open(path, newline="") as handle:
        return next(csv.reader(handle))


def _drop_column(path: Path, column: str) -> list[dict[str, str]]:
    """Rewrites ``path`` without ``column``, as code that did not log it would have; its rows."""
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        header = [name for name in reader.fieldnames if name != column]
        rows = [{name: row[name] for name in header} for row in reader]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, header, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return rows


@pytest.mark.slow
@pytest.mark.parametrize(("fixture", "column"), [(OLD_RUN, "q_target_std"), (OLD_SAC_RUN, "entropy")],
                         ids=["mtc", "sac"])
def test_a_run_folder_resumes_when_the_code_writes_a_column_its_header_lacks(tmp_path, fixture, column):
    run_dir = tmp_path / "run"
    shutil.copytree(fixture, run_dir)
    old_header = _header(run_dir / "metrics.csv")
    old_rows = _drop_column(run_dir / "metrics.csv", column)
    assert old_rows and int(old_rows[-1]["frames"]) == 300  # the fixture's checkpoint

    run_recipe(run_dir, f"resume={run_dir}", "collector.total_frames=400")

    # grown by the column, keeping the always-empty columns of the old 32
    assert _header(run_dir / "metrics.csv") == [*(name for name in old_header if name != column), column]
    rows = read_metrics(run_dir)
    assert rows[: len(old_rows)] == [{**row, column: ""} for row in old_rows]
    new_rows = rows[len(old_rows):]
    assert new_rows and all(row[column] for row in new_rows if row["updates"] != old_rows[-1]["updates"])
    frames = [int(row["frames"]) for row in rows]
    assert frames == sorted(set(frames)) and frames[-1] == 400


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "loss_columns"), [("mtc", MTC_COLUMNS), ("sac", SAC_COLUMNS)])
def test_a_fresh_run_writes_only_its_loss_columns(tmp_path, algo, loss_columns):
    run_recipe(tmp_path, f"algo={algo}", "collector.total_frames=400", "eval.interval_frames=400",
               "checkpoint.interval_frames=400")

    assert _header(tmp_path / "metrics.csv") == [*RUN_COLUMNS, *loss_columns]
    rows = read_metrics(tmp_path)
    assert all(any(row[name] for row in rows) for name in loss_columns)  # none is always empty


@pytest.mark.slow
def test_aggregate_reads_the_committed_runs_and_writes_the_committed_tables(tmp_path):
    # docs/results.md's step 5 for walker_stand, into tmp_path; final_returns.csv holds the run
    # folders as the command names them, relative to the repository
    command = [
        sys.executable, "recipes/aggregate.py", "docs/results/walker_stand/runs", "--out", str(tmp_path),
        "--paper", "docs/results/paper_table1.csv", "--reps", "2000", "--baseline", "sac", "mtc_fast_dual",
        "--preregistered", "docs/results/walker_stand/preregistered.yaml",
    ]
    subprocess.run(command, check=True, capture_output=True, env=ENV, cwd=ROOT, timeout=600)

    tables = sorted(path.name for path in WALKER_STAND.iterdir() if path.suffix in (".csv", ".md"))
    assert len(tables) >= 10
    assert [name for name in tables if not filecmp.cmp(tmp_path / name, WALKER_STAND / name, shallow=False)] == []
