"""MTC against SAC on finger_spin with the CPU-sized networks, trained one after the other.

Runs ``recipes/mtc_sac.py`` for each algorithm with the same seeds and frame budget, then
prints each run's final evaluation return (mean of 10 deterministic episodes) and the wall
time ratio MTC / SAC. Each run leaves its full run folder (metrics.csv, learning_curve.png,
policy.pt) under ``--out``.

    python benchmarks/learning.py                    # 100k frames
    python benchmarks/learning.py --frames 50000 --seeds 0 1
    python benchmarks/learning.py --frames 50000 --overrides env.batch_size=128
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "mtc_sac.py"


def train(algo: str, seed: int, frames: int, out: Path, extra: list[str]) -> tuple[float, float]:
    """Trains one run; returns ``(final eval return, wall seconds)``."""
    run_dir = out / f"{algo}_seed{seed}"
    eval_interval = min(10_000, frames)
    command = [
        sys.executable,
        str(RECIPE),
        "env=dmc/finger_spin",
        f"algo={algo}",
        "network=small",
        f"seed={seed}",
        f"collector.total_frames={frames}",
        f"eval.interval_frames={eval_interval}",
        f"checkpoint.interval_frames={frames}",
        f"hydra.run.dir={run_dir}",
        *extra,
    ]
    start = time.perf_counter()
    subprocess.run(command, check=True, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    wall = time.perf_counter() - start
    with open(run_dir / "metrics.csv", newline="") as handle:
        evals = [float(row["eval_return"]) for row in csv.DictReader(handle) if row["eval_return"]]
    return evals[-1], wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "mtc"])
    parser.add_argument("--out", type=Path, default=Path("runs/benchmarks/learning"))
    parser.add_argument("--overrides", nargs="*", default=[], help="extra Hydra overrides for every run")
    args = parser.parse_args()

    results: dict[str, list[tuple[float, float]]] = {algo: [] for algo in args.algos}
    for seed in args.seeds:
        for algo in args.algos:
            results[algo].append(train(algo, seed, args.frames, args.out / f"{args.frames}", args.overrides))

    print(f"\nfinger_spin, network=small, {args.frames} frames, seeds {args.seeds}")
    print(f"{'algo':>8} {'final eval returns':>28} {'mean':>8} {'wall s':>9}")
    for algo, runs in results.items():
        returns = [r for r, _ in runs]
        wall = sum(w for _, w in runs)
        print(f"{algo:>8} {' '.join(f'{r:.1f}' for r in returns):>28} {sum(returns) / len(returns):>8.1f} {wall:>9.0f}")
    if "mtc" in results and "sac" in results:
        ratio = sum(w for _, w in results["mtc"]) / sum(w for _, w in results["sac"])
        print(f"wall time ratio MTC / SAC: {ratio:.2f}")


if __name__ == "__main__":
    main()
