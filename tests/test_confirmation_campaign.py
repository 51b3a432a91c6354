"""``benchmarks/confirmation_campaign.py``: which run a lane takes next, claims, snapshots."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "confirmation_campaign.py"
spec = importlib.util.spec_from_file_location("confirmation_campaign", SCRIPT)
campaign = importlib.util.module_from_spec(spec)
spec.loader.exec_module(campaign)

MTC, SAC = "mtc_fast_dual", "sac"


def states(**given: str) -> dict:
    """Every job new except those named like ``sac_3="done"``."""
    result = {(m, s): "new" for m in campaign.METHODS for s in campaign.SEEDS}
    for name, state in given.items():
        method, seed = name.rsplit("_", 1)
        result[({"mtc": MTC, "sac": SAC}[method], int(seed))] = state
    return result


def test_methods_alternate_mtc_first():
    assert campaign.next_job(states()) == (MTC, 3)
    assert campaign.next_job(states(mtc_3="running")) == (SAC, 3)
    assert campaign.next_job(states(mtc_3="running", sac_3="done")) == (MTC, 4)
    assert campaign.next_job(states(mtc_3="running", sac_3="done", mtc_4="running")) == (SAC, 4)


def test_an_interrupted_run_goes_before_any_new_one():
    assert campaign.next_job(states(mtc_3="done", sac_3="done", sac_4="partial")) == (SAC, 4)
    assert campaign.next_job(states(sac_5="partial", mtc_4="partial")) == (MTC, 4)


def test_nothing_left_once_every_run_is_running_or_done():
    every = {job: "done" for job in states()}
    every[(MTC, 7)] = "running"
    assert campaign.next_job(every) is None


NEW_RUNS = sorted(
    path.parent for path in (ROOT / "docs").rglob("walker_stand_*_seed*/overrides.yaml")
    if int(path.parent.name.rsplit("_seed", 1)[1]) in campaign.SEEDS
)


@pytest.mark.parametrize("folder", NEW_RUNS, ids=[folder.name for folder in NEW_RUNS])
def test_a_new_run_gets_the_overrides_the_committed_new_seeds_recorded(folder):
    method, seed = folder.name.removeprefix("walker_stand_").rsplit("_seed", 1)
    recorded = yaml.safe_load((folder / "overrides.yaml").read_text())
    assert campaign.training_overrides((method, int(seed))) == recorded


def test_a_claim_whose_process_is_gone_is_void(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = tmp_path / "walker_stand_sac_seed3"
    folder.mkdir()
    (folder / "claimed").write_text(f"1 {os.getpid()}\n")
    assert campaign.run_state(folder) == "running"
    (folder / "claimed").write_text(f"1 {dead.pid}\n")
    assert campaign.run_state(folder) == "partial"
    assert not (folder / "claimed").exists()


def test_two_lanes_claim_different_runs(tmp_path):
    assert campaign.claim_next(tmp_path, "1") == (MTC, 3)
    assert campaign.claim_next(tmp_path, "2") == (SAC, 3)
    assert (tmp_path / "walker_stand_sac_seed3" / "claimed").read_text().startswith("2 ")


def write_run(folder: Path, frames: int, evaluated: bool) -> None:
    folder.mkdir(parents=True)
    for name in ("config.yaml", "overrides.yaml"):
        (folder / name).write_text("seed: 3\n")
    (folder / "metrics.csv").write_text(f"frames,eval_return\n5000,\n{frames},412.5\n")
    if evaluated:
        for name in campaign.EVALUATION_FILES:
            (folder / name).write_text(name)


def test_snapshot_keeps_metrics_of_every_run_and_evaluation_of_finished_ones(tmp_path, capsys):
    runs, keep = tmp_path / "runs", tmp_path / "keep"
    write_run(runs / "walker_stand_sac_seed3", 100000, evaluated=True)
    write_run(runs / "walker_stand_mtc_fast_dual_seed3", 45000, evaluated=False)
    campaign.main(["snapshot", "--runs", str(runs), "--keep", str(keep)])
    assert sorted(p.name for p in (keep / "walker_stand_mtc_fast_dual_seed3").iterdir()) == [
        "config.yaml", "metrics.csv", "overrides.yaml"]
    assert {p.name for p in (keep / "walker_stand_sac_seed3").iterdir()} == {
        "config.yaml", "overrides.yaml", "metrics.csv", *campaign.EVALUATION_FILES}
    assert "walker_stand_mtc_fast_dual_seed3: 45000 frames ->" in capsys.readouterr().out

    write_run(runs / "walker_stand_sac_seed4", 100000, evaluated=False)
    (runs / "walker_stand_sac_seed4" / "policy.pt").write_text("")
    (runs / "walker_stand_sac_seed4" / "claimed").write_text(f"2 {os.getpid()}\n")
    campaign.main(["status", "--runs", str(runs)])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 10
    assert lines[0].split() == ["walker_stand_mtc_fast_dual_seed3", "partial", "45000", "frames"]
    assert lines[5].split() == ["walker_stand_sac_seed3", "done", "100000", "frames"]
    assert lines[6].split() == ["walker_stand_sac_seed4", "evaluating", "100000", "frames"]


def test_a_lane_without_the_pinned_worktree_says_how_to_make_it(tmp_path, capsys):
    with pytest.raises(SystemExit):
        campaign.main(["lane", "1", "--runs", str(tmp_path), "--campaign", str(tmp_path / "none")])
    assert "git worktree add ../campaign 35a6a81" in capsys.readouterr().err
