"""The confirmation's runs (``docs/results/walker_stand/preregistered.yaml``): seeds 3-7 of
``mtc_fast_dual`` and ``sac`` on walker_stand, each trained and then evaluated by the pinned code.

    git worktree add ../campaign 35a6a81 && (cd ../campaign && make venv)
    nohup python benchmarks/confirmation_campaign.py lane 1 > ../runs/lane1.out 2>&1 &
    nohup python benchmarks/confirmation_campaign.py lane 2 > ../runs/lane2.out 2>&1 &
    python benchmarks/confirmation_campaign.py status     # each run's state and frames
    python benchmarks/confirmation_campaign.py snapshot   # what git keeps of each run, at a stop

A lane takes one run at a time, niced, one torch thread: first a run that a stop interrupted
(it resumes from its last checkpoint), else the next seed of the method with fewer started
seeds (MTC on a tie), so that a stop leaves both methods with as many finished seeds. Lanes
claim runs under a file lock; a claim whose process is gone is void. A lane ends when every run
is trained and evaluated.
"""

from __future__ import annotations

import argparse
import csv
import fcntl
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT.parent / "campaign"
RUNS = ROOT.parent / "runs" / "walker_stand"
KEEP = ROOT / "docs" / "in_progress" / "walker_stand"
SEEDS = (3, 4, 5, 6, 7)
SETTINGS = (
    "network=small precision=fp32 replay.capacity=100000 eval.interval_frames=10000 "
    "checkpoint.interval_frames=5000 collector.total_frames=100000"
).split()
METHODS = {"mtc_fast_dual": ["algo=mtc_fast_dual", "algo.trained_positions=8"], "sac": ["algo=sac"]}
EVALUATION_FILES = (
    "policy.pt", "learning_curve.png", "robustness.csv", "robustness.png", "compressibility.csv",
    "predictability.csv", "trajectory.csv", "trajectories.png",
)
ENV = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

Job = tuple[str, int]


def run_folder(runs: Path, job: Job) -> Path:
    method, seed = job
    return runs / f"walker_stand_{method}_seed{seed}"


def run_state(folder: Path) -> str:
    """``running`` (claimed by a live process), ``done`` (evaluated), ``partial`` or ``new``."""
    claim = folder / "claimed"
    if claim.exists():
        pid = int(claim.read_text().split()[1])
        try:
            os.kill(pid, 0)
            return "running"
        except OSError:
            claim.unlink()
    if (folder / "predictability.csv").exists() and (folder / "robustness.csv").exists():
        return "done"
    return "partial" if folder.exists() else "new"


def next_job(states: dict[Job, str]) -> Job | None:
    """An interrupted run first (lowest seed, MTC first), else the next seed of the method with
    fewer started seeds (MTC on a tie); None when nothing is left to start."""
    partial = [job for job, state in states.items() if state == "partial"]
    if partial:
        return min(partial, key=lambda job: (job[1], job[0] != "mtc_fast_dual"))
    new = [job for job, state in states.items() if state == "new"]
    if not new:
        return None
    started = {m: sum(s != "new" for (method, _), s in states.items() if method == m) for m in METHODS}
    return min(new, key=lambda job: (started[job[0]], job[0] != "mtc_fast_dual", job[1]))


def training_overrides(job: Job) -> list[str]:
    """The recipe's overrides of a new run, in the order its ``overrides.yaml`` records them."""
    method, seed = job
    return ["env=dmc/walker_stand", *METHODS[method], f"seed={seed}", *SETTINGS]


def claim_next(runs: Path, lane: str) -> Job | None:
    runs.mkdir(parents=True, exist_ok=True)
    with open(runs / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        states = {(m, s): run_state(run_folder(runs, (m, s))) for m in METHODS for s in SEEDS}
        job = next_job(states)
        if job is not None:
            folder = run_folder(runs, job)
            folder.mkdir(exist_ok=True)
            (folder / "claimed").write_text(f"{lane} {os.getpid()}\n")
        return job


def pinned_python(campaign: Path, script: str, arguments: list[str], log: Path) -> int:
    command = ["nice", "-n", "19", str(campaign / ".venv" / "bin" / "python"), script, *arguments]
    with open(log, "a") as out:
        return subprocess.call(command, cwd=campaign, env=ENV, stdout=out, stderr=subprocess.STDOUT)


def lane(runs: Path, campaign: Path, lane_id: str) -> None:
    def log(message: str) -> None:
        with open(runs / f"lane{lane_id}.log", "a") as out:
            out.write(f"{time.strftime('%F %T')} {message}\n")

    while (job := claim_next(runs, lane_id)) is not None:
        folder = run_folder(runs, job)
        if not (folder / "policy.pt").exists():
            checkpoints = folder / "checkpoints"
            if checkpoints.exists() and any(checkpoints.iterdir()):
                arguments = [f"resume={folder}"]
                log(f"resume {folder.name}")
            else:
                arguments = [*training_overrides(job), f"hydra.run.dir={folder}"]
                log(f"start {folder.name}")
            status = pinned_python(campaign, "recipes/mtc_sac.py", arguments, folder / "train.log")
            log(f"train {folder.name} rc={status}")
            if status != 0:
                (folder / "claimed").unlink()
                time.sleep(60)
                continue
        log(f"evaluate {folder.name}")
        arguments = [f"run={folder / 'policy.pt'}", f"out={folder}"]
        status = pinned_python(campaign, "recipes/evaluate.py", arguments, folder / "evaluate.log")
        log(f"evaluate {folder.name} rc={status}")
        (folder / "claimed").unlink()
        if status != 0:
            time.sleep(60)
    log("nothing left")


def last_frames(folder: Path) -> int:
    with open(folder / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    return int(rows[-1]["frames"]) if rows else 0


def snapshot(runs: Path, keep: Path) -> None:
    """Every started run's config, overrides and metrics; an evaluated run's policy, curve and
    evaluation files too."""
    for folder in sorted(runs.glob("walker_stand_*_seed*")):
        if not (folder / "metrics.csv").exists():
            continue
        kept = keep / folder.name
        kept.mkdir(parents=True, exist_ok=True)
        done = run_state(folder) == "done"
        for name in ("config.yaml", "overrides.yaml", "metrics.csv", *(EVALUATION_FILES if done else ())):
            shutil.copy2(folder / name, kept / name)
        print(f"{folder.name}: {last_frames(folder)} frames{', evaluated' if done else ''} -> {kept}")


def status(runs: Path) -> None:
    for method in METHODS:
        for seed in SEEDS:
            folder = run_folder(runs, (method, seed))
            state = run_state(folder)
            if state == "running" and (folder / "policy.pt").exists():
                state = "evaluating"
            frames = last_frames(folder) if (folder / "metrics.csv").exists() else 0
            print(f"{folder.name:36} {state:10} {frames:>6} frames")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=("lane", "status", "snapshot"))
    parser.add_argument("lane_id", nargs="?", help="the lane's name in claims and logs (lane only)")
    parser.add_argument("--runs", type=Path, default=RUNS, help="run folders (default %(default)s)")
    parser.add_argument("--campaign", type=Path, default=CAMPAIGN,
                        help="the pinned worktree with its own .venv (default %(default)s)")
    parser.add_argument("--keep", type=Path, default=KEEP, help="where snapshot copies to (default %(default)s)")
    args = parser.parse_args(argv)
    if args.command == "lane":
        if args.lane_id is None:
            parser.error("lane needs a lane id, e.g. `lane 1`")
        if not (args.campaign / ".venv" / "bin" / "python").exists():
            parser.error(f"no pinned worktree with a .venv at {args.campaign}: "
                         "git worktree add ../campaign 35a6a81 && (cd ../campaign && make venv)")
        lane(args.runs, args.campaign, args.lane_id)
    elif args.command == "status":
        status(args.runs)
    else:
        snapshot(args.runs, args.keep)


if __name__ == "__main__":
    sys.exit(main())
