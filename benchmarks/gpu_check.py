"""One command for a bare CUDA machine: what it has, update timings, the CUDA tests, a short training run.

    python3 benchmarks/gpu_check.py                  # results in --out (default $OUT, else docs/results/gpu)
    python3 benchmarks/gpu_check.py --dry-run        # every phase on the CPU, with small stand-ins

Where an import is missing it first installs ``.gpu_bundle/`` (``prepare_gpu_bundle.py`` builds
it) with ``pip install --no-index --no-deps --target`` into a folder outside the tree and starts
again with that folder on ``PYTHONPATH``, and this checkout too where ``torchrl_mtc`` is not
installed from it. Then, within ``--budget-s`` (6 minutes), it runs

1. a preflight: Python, torch, CUDA, the packages' versions, ``nvidia-smi``, and ``MUJOCO_GL``
   (``egl`` where libEGL loads, else ``disable``: nothing here renders);
2. the update timings, each row in its own process under a hard timeout: ``UpdateStep`` with
   ``make_optimizers``' fused Adams on a batch drawn by the recipe's slice sampler (episode
   starts, so the padding mask, and trajectory ids), eager and captured in a CUDA graph, for
   MTC with the paper's estimator (K = 1, fp32) and the fast one (K = 8, bf16) at 1024 x 2 and
   256 x 2, next to TorchRL's ``SACLoss`` eager;
3. the CUDA tests (``pytest -m cuda``), each under a timeout, the full log kept;
4. ``dmc/finger_spin`` for ``--frames`` frames (6k) with the paper's networks and the fastest
   1024 x 2 MTC setting, evaluated and checkpointed at the end; its metrics are kept if it
   times out;
5. at most one compiled row (``torch.compile``'s warm-up takes about a minute), if time is left.

After each phase it rewrites ``gpu_check.json`` and ``gpu_check.md`` in ``--out``, next to
``timings.log``, ``cuda_tests.log``, ``training.log`` and ``training_metrics.csv``. Without CUDA it
refuses in one line (exit status 2); ``--dry-run`` walks the same phases on the CPU with tiny
networks and the CUDA-only settings replaced by eager ones, to check the script itself.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import importlib.metadata
import importlib.util
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUNDLE = ROOT / ".gpu_bundle"
#: the modules the check imports that a bare CUDA image lacks (``prepare_gpu_bundle.PACKAGES``)
NEEDED_MODULES = ("tensordict", "torchrl", "hydra", "omegaconf", "lz4", "mujoco", "dm_control")
#: module -> distribution, of the versions the preflight reports
VERSIONS = {"torch": "torch", "numpy": "numpy", "tensordict": "tensordict", "torchrl": "torchrl",
            "hydra": "hydra-core", "mujoco": "mujoco", "dm_control": "dm-control", "pytest": "pytest"}
_INSTALLED_FLAG = "GPU_CHECK_SITE"
OBS_DIM, ACTION_DIM = 24, 6  # walker_walk
BATCH = 256  # trained transitions per update
HISTORY = 8
#: (row name, loss, trained positions K, precision): the updates timed
UPDATES = {
    "SAC fp32": ("sac", 1, "fp32"),
    "MTC K=1 fp32": ("mtc", 1, "fp32"),
    "MTC K=8 bf16": ("mtc", 8, "bf16"),
}
#: (update, hidden, mode) of the timing rows, in order; the compiled row runs last, apart
ROWS = (
    ("MTC K=8 bf16", 1024, "eager"),
    ("MTC K=8 bf16", 1024, "cudagraphs"),
    ("MTC K=1 fp32", 1024, "eager"),
    ("MTC K=1 fp32", 1024, "cudagraphs"),
    ("SAC fp32", 1024, "eager"),
    ("MTC K=8 bf16", 256, "eager"),
    ("MTC K=8 bf16", 256, "cudagraphs"),
    ("SAC fp32", 256, "eager"),
)
COMPILE_ROW = ("MTC K=8 bf16", 1024, "compile")
MODE_FLAGS = {"eager": [], "compile": ["compile=true"], "cudagraphs": ["cudagraphs=true"]}


def ensure_packages() -> None:
    """Starts this script again where an import is missing: with ``.gpu_bundle/`` installed, and
    with this checkout on ``PYTHONPATH`` where ``torchrl_mtc`` does not import from it (the
    recipe and test processes it starts inherit both)."""
    missing = [name for name in NEEDED_MODULES if importlib.util.find_spec(name) is None]
    paths, flags = [], {}
    if missing:
        wheels = sorted(BUNDLE.glob("*.whl"))
        if os.environ.get(_INSTALLED_FLAG) or not wheels:
            sys.exit(
                f"gpu_check: missing {', '.join(missing)}; run benchmarks/prepare_gpu_bundle.py on a machine "
                f"with pip first and bring {BUNDLE.relative_to(ROOT)}/ along ({len(wheels)} wheels there now)."
            )
        site = Path(tempfile.gettempdir()) / "gpu_check_site"
        shutil.rmtree(site, ignore_errors=True)
        print(f"gpu_check: installing {len(wheels)} wheels from {BUNDLE.relative_to(ROOT)}/ into {site}", flush=True)
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile",
             "--no-cache-dir", "--disable-pip-version-check", "--target", str(site), *map(str, wheels)],
            check=True,
        )
        paths.append(str(site))
        flags[_INSTALLED_FLAG] = str(site)
    package = importlib.util.find_spec("torchrl_mtc")
    if package is None or package.origin is None or Path(package.origin).resolve().parent != ROOT / "torchrl_mtc":
        if str(ROOT) in os.environ.get("PYTHONPATH", "").split(os.pathsep):
            sys.exit(f"gpu_check: torchrl_mtc does not import from {ROOT} with it on PYTHONPATH.")
        paths.append(str(ROOT))
    if paths:
        path = os.pathsep.join(filter(None, [*paths, os.environ.get("PYTHONPATH")]))
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **flags, "PYTHONPATH": path})


def gl_setting() -> tuple[str, str]:
    """``MUJOCO_GL`` as set, else ``egl`` if dm_control imports with it, else ``disable``
    (nothing here renders); and why."""
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"], "set"
    try:
        probe = subprocess.run([sys.executable, "-c", "import dm_control.suite"], capture_output=True, text=True,
                               timeout=120, env={**os.environ, "MUJOCO_GL": "egl"})
    except subprocess.TimeoutExpired:
        return "disable", "egl: importing dm_control timed out"
    if probe.returncode == 0:
        return "egl", "dm_control imports with egl"
    lines = probe.stderr.strip().splitlines()
    return "disable", f"egl failed: {lines[-1] if lines else probe.returncode}"


def preflight(device: str, gl_reason: str) -> dict:
    """What this machine has, and one finger_spin step to show that the env runs."""
    import torch

    versions = {}
    for module, distribution in VERSIONS.items():
        try:
            importlib.import_module(module)
            versions[module] = importlib.metadata.version(distribution)
        except Exception as error:  # a broken import is what the preflight reports
            versions[module] = f"{type(error).__name__}: {error}"
    try:  # built against one torch; torchrl_mtc uses none of it (prioritized replay does)
        importlib.import_module("torchrl._torchrl")
        extension = "loads"
    except ImportError as error:
        extension = f"does not load: {str(error)[:120]}"
    try:
        smi = subprocess.run(["nvidia-smi"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired) as error:
        smi = f"nvidia-smi: {error}"
    from torchrl_mtc.envs import make_env

    try:
        env = make_env("dmc", "spin", 0, domain="finger")
        steps = env.rollout(3).numel()
        env.close()
    except Exception as error:  # the training phase will fail too; the timings need no env
        steps = f"{type(error).__name__}: {error}"
    if device == "cuda":  # what the predictors work around (torchrl_mtc/modules/predictors.py)
        lstm = torch.nn.LSTM(4, 4, batch_first=True).cuda()
        with torch.autocast("cuda", dtype=torch.bfloat16):
            lstm_dtype = str(lstm(torch.zeros(1, 2, 4, device="cuda"))[0].dtype)
    else:
        lstm_dtype = "not asked (CPU)"
    return {
        "python": platform.python_version(),
        "nn_lstm_under_cuda_bf16_autocast": lstm_dtype,
        "device": torch.cuda.get_device_name() if device == "cuda" else "cpu (dry run)",
        "cuda": torch.version.cuda,
        "versions": versions,
        "torchrl_cpp_extension": extension,
        "nvidia_smi": smi.strip().splitlines()[:12],
        "mujoco_gl": f"{os.environ['MUJOCO_GL']} ({gl_reason})",
        "finger_spin_steps": steps,
        "site": os.environ.get(_INSTALLED_FLAG),
    }


def sampled_batch(num_slices: int, slice_length: int, seed: int = 0):
    """A batch from the recipe's slice sampler over 50-step episodes (padding mask, trajectory ids)."""
    import torch
    from tensordict import TensorDict

    from torchrl_mtc.data import TRAJECTORY_KEY, make_slice_replay_buffer

    torch.manual_seed(seed)
    episodes, steps = 64, 50
    observations = torch.randn(episodes, steps + 1, OBS_DIM)
    done = torch.zeros(episodes, steps, 1, dtype=torch.bool)
    done[:, -1] = True  # time limit: done, not terminated
    transitions = TensorDict(
        {
            "observation": observations[:, :-1],
            "action": torch.rand(episodes, steps, ACTION_DIM) * 2 - 1,
            "next": {"observation": observations[:, 1:], "reward": torch.randn(episodes, steps, 1),
                     "done": done, "terminated": torch.zeros_like(done)},
            TRAJECTORY_KEY: torch.arange(episodes).unsqueeze(-1).expand(episodes, steps),
        },
        [episodes, steps],
    ).reshape(-1)
    replay = make_slice_replay_buffer(episodes * steps, slice_length, num_slices)
    replay.extend(transitions)
    return replay.sample()


def update_step(update: str, hidden: int, mode: str, device: str):
    """The recipe's update of a row and the batch it trains on, on ``device``."""
    import torch
    from torchrl.data import Bounded
    from torchrl.objectives import SoftUpdate

    from torchrl_mtc.modules import make_mtc_networks
    from torchrl_mtc.objectives import loss_parameter_groups, make_loss
    from torchrl_mtc.training import UpdateStep, make_optimizers

    algo, positions, precision = UPDATES[update]
    torch.manual_seed(0)
    networks = make_mtc_networks(
        OBS_DIM, Bounded(-1.0, 1.0, shape=(ACTION_DIM,)), actor_hidden=(hidden, hidden),
        critic_hidden=(hidden, hidden),
    ).to(device)
    if algo == "mtc":
        loss = make_loss("mtc", networks, history_length=HISTORY, trained_positions=positions, precision=precision)
        batch = sampled_batch(BATCH // positions, loss.slice_length)
    else:
        loss = make_loss("sac", networks)
        batch = sampled_batch(BATCH, 1)[:, 0]
    cudagraphs = mode == "cudagraphs"
    optimizers = make_optimizers(loss_parameter_groups(loss), 1e-4, capturable=cudagraphs)
    step = UpdateStep(loss, optimizers, SoftUpdate(loss, tau=0.01), 2, compile=mode == "compile", cudagraphs=cudagraphs)
    return step, batch.to(device)


def time_row(update: str, hidden: int, mode: str, device: str, iterations: int, warmup: int) -> dict:
    """Warm-up seconds and median milliseconds per update (and microseconds per trained transition)."""
    import torch

    step, batch = update_step(update, hidden, mode, device)
    synchronize = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    start = time.perf_counter()
    for _ in range(warmup):  # compile, CUDA-graph warm-up and capture
        step(batch)
    synchronize()
    warmup_s = time.perf_counter() - start
    durations = []
    for _ in range(iterations):
        start = time.perf_counter()
        step(batch)
        synchronize()
        durations.append(time.perf_counter() - start)
    median = statistics.median(durations)
    return {"warmup_s": round(warmup_s, 1), "ms_per_update": round(1e3 * median, 3),
            "us_per_transition": round(1e6 * median / BATCH, 3)}


class Check:
    """The check's state: its settings, the time left, the report it rewrites after each phase."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.device = "cpu" if args.dry_run else "cuda"
        self.started = time.perf_counter()
        self.out: Path = args.out
        self.out.mkdir(parents=True, exist_ok=True)
        self.report: dict = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "dry_run": args.dry_run,
                             "budget_s": args.budget_s, "phases": []}

    def left(self) -> float:
        return self.args.budget_s - (time.perf_counter() - self.started)

    def timeout(self, limit: float, reserve: float = 0.0) -> float:
        """``limit``, or what is left of the budget less ``reserve`` if that is shorter."""
        return max(min(limit, self.left() - reserve), 0.0)

    def finish_phase(self, name: str, result) -> None:
        self.report[name] = result
        self.report["phases"].append(name)
        self.report["elapsed_s"] = round(time.perf_counter() - self.started, 1)
        (self.out / "gpu_check.json").write_text(json.dumps(self.report, indent=2) + "\n")
        (self.out / "gpu_check.md").write_text(markdown(self.report))
        print(f"gpu_check: {name} done at {self.report['elapsed_s']} s", flush=True)

    def run_row(self, update: str, hidden: int, mode: str, limit: float) -> dict:
        row = {"update": update, "hidden": hidden, "mode": mode}
        stand_in = self.args.dry_run and mode != "eager"
        if stand_in:  # CUDA graphs need CUDA; a CPU compile takes minutes
            row["stand_in"] = "eager on the CPU"
        timeout = self.timeout(limit)
        if timeout < 5.0:
            return {**row, "skipped": "budget"}
        command = [sys.executable, str(Path(__file__).resolve()), "--row", update, str(hidden),
                   "eager" if stand_in else mode, "--iterations", str(self.args.iterations), "--warmup", str(self.args.warmup),
                   "--device", self.device]
        try:
            result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as error:
            log_output(self.out / "timings.log", f"{update} {hidden} {mode}", error.stdout, error.stderr)
            return {**row, "skipped": f"timed out after {timeout:.0f} s"}
        log_output(self.out / "timings.log", f"{update} {hidden} {mode}", result.stdout, result.stderr)
        if result.returncode != 0:
            lines = result.stderr.strip().splitlines()
            return {**row, "skipped": f"exit {result.returncode}: {lines[-1][:300] if lines else ''}"}
        return {**row, **json.loads(result.stdout.strip().splitlines()[-1])}

    def cuda_tests(self) -> dict:
        timeout = self.timeout(self.args.tests_timeout_s, reserve=self.args.train_timeout_s)
        command = [sys.executable, "-m", "pytest", "-v", "-rA", "-m", "cuda", "tests/test_cuda.py"]
        if importlib.util.find_spec("pytest_timeout") is not None:
            command.append(f"--timeout={self.args.test_timeout_s:.0f}")
        log = self.out / "cuda_tests.log"
        try:
            result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as error:
            log_output(log, " ".join(command[2:]), error.stdout, error.stderr)
            return {"passed": False, "summary": f"timed out after {timeout:.0f} s"}
        log_output(log, " ".join(command[2:]), result.stdout, result.stderr)
        lines = [line for line in result.stdout.splitlines() if line.strip()]
        return {"passed": result.returncode == 0, "summary": lines[-1] if lines else result.stderr[-500:]}

    def train(self, flags: list[str]) -> dict:
        run_dir = Path(tempfile.mkdtemp(prefix="gpu_check_")) / "finger_spin"
        frames = self.args.frames
        command = [
            sys.executable, str(ROOT / "recipes" / "mtc_sac.py"), "env=dmc/finger_spin", f"device={self.device}",
            f"collector.total_frames={frames}", f"collector.init_random_frames={min(1000, frames // 2)}",
            f"eval.interval_frames={frames}", "eval.episodes=2", f"checkpoint.interval_frames={frames}",
            f"logger.interval_frames={max(frames // 6, 100)}", f"hydra.run.dir={run_dir}", *flags,
        ]
        if self.args.dry_run:
            command += ["network=tiny", "env.batch_size=16", "env.episode_length=100", "replay.pin_memory=false"]
        timeout = self.timeout(self.args.train_timeout_s)
        result: dict = {"flags": flags, "frames_asked": frames}
        try:
            process = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
            finished, stdout, stderr = process.returncode == 0, process.stdout, process.stderr
            if not finished:
                result["error"] = stderr.strip().splitlines()[-1][:500] if stderr.strip() else f"exit {process.returncode}"
        except subprocess.TimeoutExpired as error:
            finished, stdout, stderr = False, error.stdout, error.stderr
            result["error"] = f"timed out after {timeout:.0f} s"
        log_output(self.out / "training.log", " ".join(command[1:]), stdout, stderr)
        result["finished"] = finished
        metrics = run_dir / "metrics.csv"
        if metrics.exists():  # partial rows too, when it timed out
            shutil.copy(metrics, self.out / "training_metrics.csv")
            with metrics.open(newline="") as file:
                rows = list(csv.DictReader(file))
            if rows:
                last = rows[-1]
                seconds = float(last["time_s"])
                result.update(
                    frames=int(last["frames"]), updates=int(last["updates"]), seconds=round(seconds, 1),
                    frames_per_s=round(int(last["frames"]) / seconds, 1),
                    updates_per_s=round(int(last["updates"]) / seconds, 1),
                    eval_return=next((row["eval_return"] for row in reversed(rows) if row["eval_return"]), None),
                )
        result["checkpoint"] = any((run_dir / "checkpoints").glob("checkpoint_*.pt"))
        result["policy_file"] = (run_dir / "policy.pt").exists()
        shutil.rmtree(run_dir.parent, ignore_errors=True)
        return result


def log_output(path: Path, title: str, stdout: str | bytes | None, stderr: str | bytes | None) -> None:
    def text(value: str | bytes | None) -> str:
        return value.decode(errors="replace") if isinstance(value, bytes) else value or ""

    with path.open("a") as log:
        log.write(f"===== {title}\n----- stdout\n{text(stdout)}\n----- stderr\n{text(stderr)}\n")


def training_flags(timings: list[dict], dry_run: bool) -> list[str]:
    """The paper's networks with the fastest 1024 x 2 MTC row's settings (K = 8 bf16 eager if none ran)."""
    timed = [row for row in timings if row["hidden"] == 1024 and row["update"].startswith("MTC")
             and "ms_per_update" in row and "stand_in" not in row]
    fastest = min(timed, key=lambda row: row["us_per_transition"]) if timed else {"update": "MTC K=8 bf16", "mode": "eager"}
    _, positions, precision = UPDATES[fastest["update"]]
    flags = [] if dry_run else ["network=paper"]
    return [*flags, f"algo.trained_positions={positions}", f"precision={precision}", *MODE_FLAGS[fastest["mode"]]]


def markdown(report: dict) -> str:
    lines = ["# GPU check", ""]
    if "preflight" in report:
        pre = report["preflight"]
        versions = ", ".join(f"{name} {version}" for name, version in pre["versions"].items())
        lines += [f"{pre['device']}, CUDA {pre['cuda']}, Python {pre['python']}; {versions}; "
                  f"MUJOCO_GL={pre['mujoco_gl']}; nn.LSTM under CUDA bf16 autocast: "
                  f"{pre['nn_lstm_under_cuda_bf16_autocast']}; {report['date']}"
                  f"{' (dry run: CPU stand-ins)' if report['dry_run'] else ''}.", ""]
    if "timings" in report:
        lines += ["| update | hidden | mode | warm-up s | ms per update | us per transition |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for row in report["timings"] + report.get("compile", []):
            cells = [row["update"], str(row["hidden"]), row["mode"] + (f" ({row['stand_in']})" if "stand_in" in row else "")]
            if "skipped" in row:
                cells += ["-", f"skipped: {row['skipped']}", "-"]
            else:
                cells += [str(row["warmup_s"]), str(row["ms_per_update"]), str(row["us_per_transition"])]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if "cuda_tests" in report:
        tests = report["cuda_tests"]
        lines += [f"CUDA tests: {'passed' if tests['passed'] else 'FAILED'} ({tests['summary']}).", ""]
    if "training" in report:
        train = report["training"]
        parts = []
        if "frames" in train:
            parts.append(f"{train['frames']} of {train['frames_asked']} frames in {train['seconds']} s, "
                         f"{train['frames_per_s']} frames/s, {train['updates_per_s']} updates/s, "
                         f"evaluation return {train['eval_return']}")
        parts.append("finished" if train["finished"] else f"did not finish: {train.get('error')}")
        parts.append(f"checkpoint {'written' if train['checkpoint'] else 'missing'}")
        text = f"finger_spin, {' '.join(train['flags'])}: {'; '.join(parts)}."
        lines += [text, ""]
    lines.append(f"Phases done: {', '.join(report['phases'])}, in {report['elapsed_s']} s.")
    return "\n".join(lines) + "\n"


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default_out = Path(os.environ["OUT"]) if os.environ.get("OUT") else ROOT / "docs" / "results" / "gpu"
    parser.add_argument("--out", type=Path, default=default_out, help="results folder (default $OUT, else docs/results/gpu)")
    parser.add_argument("--dry-run", action="store_true", help="every phase on the CPU with small stand-ins")
    parser.add_argument("--budget-s", type=float, default=360.0, help="wall-clock budget of the whole check")
    parser.add_argument("--iterations", type=int, default=30, help="timed updates per row")
    parser.add_argument("--warmup", type=int, default=8, help="updates before the timed ones (CUDA graphs: 5 + capture)")
    parser.add_argument("--frames", type=int, default=6000, help="finger_spin training frames")
    parser.add_argument("--row-timeout-s", type=float, default=40.0)
    parser.add_argument("--tests-timeout-s", type=float, default=120.0, help="all CUDA tests together")
    parser.add_argument("--test-timeout-s", type=float, default=60.0, help="each CUDA test")
    parser.add_argument("--train-timeout-s", type=float, default=110.0)
    parser.add_argument("--compile-timeout-s", type=float, default=100.0)
    parser.add_argument("--row", nargs=3, metavar=("UPDATE", "HIDDEN", "MODE"), help=argparse.SUPPRESS)
    parser.add_argument("--device", default="cuda", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.dry_run:
        args.frames = min(args.frames, 300)
        args.iterations = min(args.iterations, 3)
        args.warmup = min(args.warmup, 1)
    return args


def main() -> None:
    args = parse_args()
    ensure_packages()
    import torch

    if args.row:  # one timing row, in its own process
        update, hidden, mode = args.row
        if args.device == "cpu":
            torch.set_num_threads(1)
        print(json.dumps(time_row(update, int(hidden), mode, args.device, args.iterations, args.warmup)))
        return
    if not args.dry_run and not torch.cuda.is_available():
        print("gpu_check: this machine has no CUDA device (torch.cuda.is_available() is False); "
              "run it on a GPU machine, or pass --dry-run to walk the phases on the CPU.", file=sys.stderr)
        sys.exit(2)
    os.environ["MUJOCO_GL"], gl_reason = gl_setting()
    check = Check(args)
    check.finish_phase("preflight", preflight(check.device, gl_reason))
    if args.dry_run:  # the tiny rows of the dry run: 32 x 2 networks
        rows = [(update, 32, mode) for update, _, mode in ROWS[:2]]
    else:
        rows = list(ROWS)
    reserve = args.tests_timeout_s + args.train_timeout_s
    check.finish_phase("timings", [
        check.run_row(update, hidden, mode, min(args.row_timeout_s, max(check.left() - reserve, 0.0)))
        for update, hidden, mode in rows
    ])
    check.finish_phase("cuda_tests", check.cuda_tests())
    check.finish_phase("training", check.train(training_flags(check.report["timings"], args.dry_run)))
    update, hidden, mode = COMPILE_ROW
    check.finish_phase("compile", [check.run_row(update, 32 if args.dry_run else hidden, mode, args.compile_timeout_s)])
    print((args.out / "gpu_check.md").read_text())
    if not (check.report["cuda_tests"]["passed"] and check.report["training"]["finished"]):
        sys.exit(1)


if __name__ == "__main__":
    main()
