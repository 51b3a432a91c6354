"""Builds ``.gpu_bundle/``: the wheels a bare CUDA machine lacks to run ``benchmarks/gpu_check.py``.

    .venv/bin/python benchmarks/prepare_gpu_bundle.py

The CUDA machines this project is lent have Python 3.12 with torch, numpy, scipy, matplotlib,
pyyaml, pytest, tqdm and tensorboard, reach no package registry, and take the working tree with
at most 64 MiB in all. This script downloads, for CPython 3.12 on manylinux x86-64 and without
their dependencies, the packages in :data:`PACKAGES` at the versions this venv has (those the
tests pass with), builds a wheel of antlr4-python3-runtime (published as a source archive only;
pure Python), and trims dm_control's wheel (56 MB) to what the suite's state tasks load: without
``locomotion/``, the dog's assets and the test assets it is about 6 MB. It prints each wheel's
size and the total with the tracked working tree, and exits non-zero above 64 MiB.
``gpu_check.py`` installs the folder by itself (``pip install --no-index --no-deps --target``)
when an import is missing.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUNDLE = ROOT / ".gpu_bundle"
LIMIT_BYTES = 64 * 2**20
#: what the CUDA image lacks of torchrl-mtc's, its recipe's and its envs' dependencies
PACKAGES = (
    "torchrl",
    "tensordict",
    "pyvers",
    "hoptorch",
    "hydra-core",
    "omegaconf",
    "lz4",
    "mujoco",
    "dm-control",
    "dm-env",
    "dm-tree",
    "glfw",
    "pyopengl",
    "gymnasium",
    "farama-notifications",
)
#: published as a source archive only (pure Python): built into a wheel here
SOURCE_ONLY = ("antlr4-python3-runtime",)
PLATFORMS = (
    "manylinux_2_28_x86_64",
    "manylinux_2_27_x86_64",
    "manylinux_2_24_x86_64",
    "manylinux_2_17_x86_64",
    "manylinux2014_x86_64",
    "manylinux1_x86_64",
)
#: folders of dm_control that the suite's state tasks never read
DM_CONTROL_UNUSED = (
    "dm_control/locomotion/",
    "dm_control/suite/dog_assets/",
    "dm_control/mujoco/testing/",
    "dm_control/mjcf/test_assets/",
)


def pinned(name: str) -> str:
    return f"{name}=={importlib.metadata.version(name)}"


def download(names: tuple[str, ...], folder: Path) -> None:
    platforms = [argument for platform in PLATFORMS for argument in ("--platform", platform)]
    subprocess.run(
        [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
         "--python-version", "3.12", "--implementation", "cp", *platforms, "-d", str(folder),
         *map(pinned, names)],
        check=True,
    )


def build_wheels(names: tuple[str, ...], folder: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(folder), *map(pinned, names)],
        check=True,
    )


def trim_wheel(wheel: Path, unused: tuple[str, ...]) -> None:
    """Rewrites ``wheel`` without the files under ``unused`` (its RECORD too)."""
    trimmed = wheel.with_suffix(".trimmed")
    with zipfile.ZipFile(wheel) as source, zipfile.ZipFile(trimmed, "w", zipfile.ZIP_DEFLATED) as target:
        for item in source.infolist():
            if item.filename.startswith(unused):
                continue
            data = source.read(item)
            if item.filename.endswith(".dist-info/RECORD"):
                rows = data.decode().splitlines(keepends=True)
                data = "".join(row for row in rows if not row.startswith(unused)).encode()
            target.writestr(item, data)
    trimmed.replace(wheel)


def tracked_bytes() -> int:
    """Bytes of the files git tracks (what travels besides the bundle)."""
    names = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.decode().split("\0")
    return sum((ROOT / name).stat().st_size for name in names if name and (ROOT / name).is_file())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=BUNDLE, help="the bundle folder (replaced)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        download(PACKAGES, folder)
        build_wheels(SOURCE_ONLY, folder)
        (dm_control,) = folder.glob("dm_control-*.whl")
        trim_wheel(dm_control, DM_CONTROL_UNUSED)
        shutil.rmtree(args.out, ignore_errors=True)
        shutil.copytree(folder, args.out)
    wheels = sorted(args.out.glob("*.whl"))
    for wheel in wheels:
        print(f"{wheel.stat().st_size / 2**20:7.2f} MiB  {wheel.name}")
    bundle = sum(wheel.stat().st_size for wheel in wheels)
    total = bundle + tracked_bytes()
    print(f"{bundle / 2**20:7.2f} MiB  {len(wheels)} wheels in {args.out}")
    print(f"{total / 2**20:7.2f} MiB  with the tracked working tree (limit {LIMIT_BYTES / 2**20:.0f} MiB)")
    if total > LIMIT_BYTES:
        sys.exit(f"prepare_gpu_bundle: {total / 2**20:.1f} MiB exceeds the {LIMIT_BYTES / 2**20:.0f} MiB that travels.")


if __name__ == "__main__":
    main()
