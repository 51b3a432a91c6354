"""Tables and figures of a sweep of training runs (paper Table 1, Figures 2 and 3, rliable).

    python recipes/aggregate.py multirun/<time>            # writes multirun/<time>/aggregate/
    python recipes/aggregate.py multirun/<time> --out results --reps 2000
    python recipes/aggregate.py multirun/<time> --paper docs/results/paper_table1.csv
    python recipes/aggregate.py multirun/<time> --frames 50000   # runs still training, at 50k
    python recipes/aggregate.py multirun/<time> --baseline sac mtc   # an ablation against both
    python recipes/aggregate.py runs --preregistered docs/results/walker_stand/preregistered.yaml

Every folder under the sweep holding ``config.yaml`` and ``metrics.csv`` is a run; its
``robustness*.csv`` (the paper's sweeps and any single sweep evaluated beside them),
``compressibility.csv``, ``predictability.csv``, ``trajectory.csv`` and ``episode.mp4``
(``evaluate.py``) are used when present. Runs are grouped by task and method (``algo.name``);
runs trained with distractors count as their own task. Tables cover the tasks every method
has, each method with all its seeds on them; ``comparison.csv`` sets each method against each baseline.
``--preregistered`` adds ``confirmation.csv`` / ``.md``: the hypotheses of that file tested on its
seeds only. The analysis itself is :mod:`torchrl_mtc.analysis` (:func:`~torchrl_mtc.analysis.aggregate`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from torchrl_mtc.analysis import aggregate


def main(argv: Sequence[str] | None = None) -> None:
    # Options left out are left out of the namespace too, so that aggregate() gives their defaults.
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], argument_default=argparse.SUPPRESS)
    parser.add_argument("root", type=Path, help="a multirun folder (or any folder holding run folders)")
    parser.add_argument("--out", type=Path, help="output folder (default: <root>/aggregate)")
    parser.add_argument("--confidence", type=float, help="coverage of the paper's intervals")
    parser.add_argument("--reps", type=int, help="bootstrap replicates of the IQM intervals")
    parser.add_argument(
        "--paper", type=Path,
        help="a CSV of published scores (task, method, mean, ci, seeds, steps) to set beside these",
    )
    parser.add_argument(
        "--frame-steps", type=int, nargs="+", help="time steps of the episode.mp4 frames shown side by side"
    )
    parser.add_argument("--trajectory-steps", type=int, help="steps of trajectory.csv plotted")
    parser.add_argument(
        "--frames", type=int,
        help="compare the runs' training evaluations at this many frames (runs still training)",
    )
    parser.add_argument(
        "--dual-only", action="store_true",
        help="only the dual's files (dual.csv, dual_rates.csv, dual.png) of every run's training log",
    )
    parser.add_argument(
        "--baseline", dest="baselines", nargs="+",
        help="the methods comparison.csv sets the others against, each pair once (sac)",
    )
    parser.add_argument("--significance", type=float, help="level of comparison.csv's Welch tests (0.1)")
    parser.add_argument(
        "--preregistered", type=Path,
        help="a hypotheses file (docs/results/walker_stand/preregistered.yaml): confirmation.csv tests it",
    )
    out = aggregate(**vars(parser.parse_args(argv)))
    print(f"aggregate written to {out}")
    for name in sorted(path.name for path in out.iterdir()):
        print(f"  {name}")


if __name__ == "__main__":
    main()
