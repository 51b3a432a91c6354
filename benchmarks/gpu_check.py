"""One command for the first GPU machine: CUDA tests, update timings, a short training run.

    python benchmarks/gpu_check.py                     # writes docs/results/gpu/gpu_check.{json,md}
    python benchmarks/gpu_check.py --budget-s 300 --out /tmp/gpu

On a machine with CUDA it

1. runs the CUDA-only tests (``pytest -m cuda``: updates on the GPU, CUDA graphs against eager,
   the recipe on ``device=cuda``);
2. times the recipe's update (``UpdateStep`` with ``make_optimizers``' fused Adams) eager,
   compiled (``torch.compile``) and captured in a CUDA graph (``CudaGraphModule``), for MTC with
   the paper's estimator (K = 1, fp32) and the fast one (K = 8, bf16), at the paper's 1024 x 2
   actor and critic and at 256 x 2, next to TorchRL's ``SACLoss`` eager at the same size;
3. trains ``dmc/finger_spin`` for 20k frames with the fastest 1024 x 2 setting and reports its
   frames and updates per second;

and writes one JSON and one Markdown summary. Everything stays within ``--budget-s`` (8 minutes
by default): a timing whose compile warm-up would not fit is skipped and says so. Without CUDA
it refuses in one line.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from update_speed import ACTION_DIM, OBS_DIM, _batch  # noqa: E402

#: (name, trained positions K, precision) of the MTC settings timed
SETTINGS = (("K=1 fp32", 1, "fp32"), ("K=8 bf16", 8, "bf16"))
#: (name, UpdateStep arguments) of the update modes timed
MODES = (
    ("eager", {}),
    ("compile", {"compile": True}),
    ("cudagraphs", {"cudagraphs": True}),
)
#: the recipe's flags of each mode
MODE_FLAGS = {"eager": [], "compile": ["compile=true"], "cudagraphs": ["cudagraphs=true"]}


def _update_step(algo: str, hidden: int, positions: int, precision: str, **mode):
    from torchrl.data import Bounded
    from torchrl.objectives import SoftUpdate

    from torchrl_mtc.modules import make_mtc_networks
    from torchrl_mtc.objectives import loss_parameter_groups, make_loss
    from torchrl_mtc.training import UpdateStep, make_optimizers

    torch.manual_seed(0)
    networks = make_mtc_networks(
        OBS_DIM, Bounded(-1.0, 1.0, shape=(ACTION_DIM,)), actor_hidden=(hidden, hidden),
        critic_hidden=(hidden, hidden),
    ).cuda()
    if algo == "mtc":
        loss = make_loss("mtc", networks, history_length=8, trained_positions=positions, precision=precision)
    else:
        loss = make_loss("sac", networks)
    optimizers = make_optimizers(loss_parameter_groups(loss), 1e-4, capturable=bool(mode.get("cudagraphs")))
    autocast = torch.bfloat16 if algo == "sac" and precision == "bf16" else None
    return UpdateStep(loss, optimizers, SoftUpdate(loss, tau=0.01), 2, autocast=autocast, **mode)


def time_update(algo: str, hidden: int, positions: int, precision: str, mode: dict, iterations: int) -> dict:
    """Warm-up seconds and median milliseconds per update (and per trained transition)."""
    step = _update_step(algo, hidden, positions, precision, **mode)
    slices = 256 // positions
    batch = (_batch(slices, 8 + positions - 1) if algo == "mtc" else _batch(256, 1)[:, 0].clone()).cuda()
    start = time.perf_counter()
    for _ in range(8):  # compile, CUDA-graph warm-up and capture
        step(batch)
    torch.cuda.synchronize()
    warmup = time.perf_counter() - start
    durations = []
    for _ in range(iterations):
        start = time.perf_counter()
        step(batch)
        torch.cuda.synchronize()
        durations.append(time.perf_counter() - start)
    median = statistics.median(durations)
    return {"warmup_s": round(warmup, 1), "ms_per_update": round(1e3 * median, 3),
            "us_per_transition": round(1e6 * median / 256, 3)}


def run_cuda_tests(timeout: float) -> dict:
    command = [sys.executable, "-m", "pytest", "-q", "-m", "cuda", "tests/test_cuda.py"]
    try:
        result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"passed": False, "summary": f"timed out after {timeout:.0f} s"}
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    return {"passed": result.returncode == 0, "summary": lines[-1] if lines else result.stderr[-500:]}


def train_finger_spin(flags: list[str], frames: int, timeout: float) -> dict:
    run_dir = Path(tempfile.mkdtemp(prefix="gpu_check_")) / "finger_spin"
    command = [
        sys.executable, str(ROOT / "recipes" / "mtc_sac.py"), "env=dmc/finger_spin", "device=cuda",
        f"collector.total_frames={frames}", "eval.interval_frames=10000", "eval.episodes=2",
        "checkpoint.interval_frames=10000", f"hydra.run.dir={run_dir}", *flags,
    ]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    try:
        result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"flags": flags, "finished": False, "error": f"timed out after {timeout:.0f} s"}
    metrics = run_dir / "metrics.csv"
    if result.returncode != 0 or not metrics.exists():
        return {"flags": flags, "finished": False, "error": result.stderr[-1500:]}
    with metrics.open(newline="") as file:
        last = list(csv.DictReader(file))[-1]
    seconds = float(last["time_s"])
    return {
        "flags": flags, "finished": True, "frames": int(last["frames"]), "updates": int(last["updates"]),
        "seconds": round(seconds, 1), "frames_per_s": round(int(last["frames"]) / seconds, 1),
        "updates_per_s": round(int(last["updates"]) / seconds, 1), "eval_return": last["eval_return"],
    }


def markdown(report: dict) -> str:
    lines = [
        "# GPU check", "",
        f"{report['device']}; torch {report['torch']}; {report['date']}; "
        f"`python benchmarks/gpu_check.py` in {report['total_s']:.0f} s.", "",
        f"CUDA tests: {'passed' if report['cuda_tests']['passed'] else 'FAILED'} "
        f"({report['cuda_tests']['summary']})", "",
        "| update | hidden | mode | warm-up s | ms per update | us per transition |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in report["timings"]:
        cells = [row["update"], str(row["hidden"]), row["mode"]]
        if "skipped" in row:
            cells += ["-", f"skipped: {row['skipped']}", "-"]
        else:
            cells += [str(row["warmup_s"]), str(row["ms_per_update"]), str(row["us_per_transition"])]
        lines.append("| " + " | ".join(cells) + " |")
    train = report["training"]
    lines += ["", f"finger_spin, {' '.join(train.get('flags', [])) or 'eager'}: "]
    if train.get("finished"):
        lines[-1] += (
            f"{train['frames']} frames in {train['seconds']} s: {train['frames_per_s']} frames/s, "
            f"{train['updates_per_s']} updates/s, last evaluation return {train['eval_return']}."
        )
    else:
        lines[-1] += f"did not finish: {train.get('error', 'skipped')}"
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget-s", type=float, default=480.0, help="wall-clock budget of the whole check")
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--frames", type=int, default=20_000, help="finger_spin training frames")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "gpu")
    args = parser.parse_args()
    if not torch.cuda.is_available():
        sys.exit("gpu_check: this machine has no CUDA device (torch.cuda.is_available() is False); run it on a GPU machine.")
    start = time.perf_counter()

    def left() -> float:
        return args.budget_s - (time.perf_counter() - start)

    report = {
        "device": torch.cuda.get_device_name(), "torch": torch.__version__, "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d"), "budget_s": args.budget_s,
    }
    report["cuda_tests"] = run_cuda_tests(timeout=min(150.0, left()))
    # training needs about half of what is left after the tests; a compile warm-up about a minute
    train_reserve = 0.45 * left()
    timings = []
    for hidden in (1024, 256):
        rows = [("SAC fp32", "sac", 1, "fp32", "eager", {})]
        rows += [(f"MTC {name}", "mtc", k, precision, mode, arguments)
                 for name, k, precision in SETTINGS for mode, arguments in MODES]
        for update, algo, k, precision, mode, arguments in rows:
            row = {"update": update, "hidden": hidden, "mode": mode}
            if left() - train_reserve < (75.0 if mode == "compile" else 15.0):
                row["skipped"] = "budget"
            else:
                try:
                    row.update(time_update(algo, hidden, k, precision, arguments, args.iterations))
                except Exception as error:  # a mode that fails on this GPU is reported, not fatal
                    row["skipped"] = f"{type(error).__name__}: {str(error).splitlines()[0][:200]}"
            timings.append(row)
            print(row, flush=True)
    report["timings"] = timings
    paper = [r for r in timings if r["hidden"] == 1024 and r["update"].startswith("MTC") and "skipped" not in r]
    fastest = min(paper, key=lambda r: r["us_per_transition"]) if paper else None
    flags = ["network=paper"]
    if fastest is not None:
        k, precision = {f"MTC {n}": (k, p) for n, k, p in SETTINGS}[fastest["update"]]
        flags += [f"algo.trained_positions={k}", f"precision={precision}", *MODE_FLAGS[fastest["mode"]]]
    report["training"] = train_finger_spin(flags, args.frames, timeout=max(left() - 10.0, 30.0))
    report["total_s"] = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_check.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "gpu_check.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
