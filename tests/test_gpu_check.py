"""``benchmarks/gpu_check.py`` without a GPU: it refuses, and its dry run walks every phase."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "gpu_check.py"
PHASES = ["preflight", "timings", "cuda_tests", "training", "compile"]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}


def run_check(*arguments: str, timeout: float = 600) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=ENV, cwd=ROOT)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_without_cuda_it_refuses_in_one_line(tmp_path):
    result = run_check("--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "no CUDA device" in result.stderr and "--dry-run" in result.stderr
    assert not (tmp_path / "out").exists()


def test_out_of_time_every_phase_still_writes_its_result(tmp_path):
    result = run_check("--dry-run", "--budget-s", "0", "--out", str(tmp_path))
    assert result.returncode == 1, result.stderr[-2000:]  # the tests and the training did not run
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["phases"] == PHASES
    assert report["preflight"]["finger_spin_steps"] == 3
    assert all(row["skipped"] == "budget" for row in report["timings"] + report["compile"])
    assert not report["cuda_tests"]["passed"] and "timed out" in report["cuda_tests"]["summary"]
    assert not report["training"]["finished"] and "timed out" in report["training"]["error"]
    assert "Phases done: preflight, timings, cuda_tests, training, compile" in (tmp_path / "gpu_check.md").read_text()


@pytest.mark.slow
def test_a_dry_run_walks_every_phase_on_the_cpu(tmp_path):
    result = run_check("--dry-run", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr[-2000:]
    for phase in PHASES:
        assert f"gpu_check: {phase} done" in result.stdout
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["phases"] == PHASES and report["dry_run"]
    rows = report["timings"] + report["compile"]
    assert [row["mode"] for row in rows] == ["eager", "cudagraphs", "compile"]
    assert all(row["ms_per_update"] > 0 for row in rows)
    assert all(row["stand_in"] == "eager on the CPU" for row in rows[1:])
    assert report["cuda_tests"]["passed"]  # skipped without CUDA
    training = report["training"]
    assert training["finished"] and training["frames"] == 300 and training["checkpoint"] and training["policy_file"]
    metrics = (tmp_path / "training_metrics.csv").read_text().splitlines()
    assert metrics[0].startswith("frames,") and len(metrics) > 2
    for log in ("timings.log", "cuda_tests.log", "training.log"):
        assert (tmp_path / log).read_text().startswith("=====")
