"""Env steps per second of finger_spin with every perturbation composed, against unperturbed envs.

The envs run in one process, interleaved over several rounds so that load from
other processes hits them alike; the median round is reported:

- ``plain``: ``DMControlEnv("finger", "spin")``, float64 dicts of observations;
- ``flat``: ``make_dmc_env("finger", "spin")``, one float32 ``"observation"``;
- ``no-ops``: ``flat`` plus four transforms that do nothing: TorchRL's cost of
  dispatching to four more transforms, the floor under ``perturbed``;
- ``perturbed``: ``flat`` plus mass scaling (a range, resampled every reset),
  observation noise, 8 spurious distractors and action noise.

The policy replays uniformly random actions drawn beforehand, so that the
figures measure the env and not the sampling of actions. Times are CPU time of
this process (``time.process_time``), which other processes on the machine
disturb less than wall-clock time. Overhead is the extra time per step:
``t_perturbed / t_base - 1``.

Usage::

    MUJOCO_GL=egl python benchmarks/transform_overhead.py [--steps 2000] [--rounds 9]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from torchrl.envs import DMControlEnv, EnvBase, Transform, TransformedEnv  # noqa: E402

from torchrl_mtc.envs import apply_perturbations, make_dmc_env  # noqa: E402


class ReplayActions:
    """A policy that plays back actions drawn from the env's action spec beforehand."""

    def __init__(self, env: EnvBase, steps: int) -> None:
        self.actions = env.full_action_spec["action"].rand((steps,))
        self.step = 0

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("action", self.actions[self.step % len(self.actions)])
        self.step += 1
        return tensordict


def no_op_transforms(env: TransformedEnv, count: int) -> TransformedEnv:
    for _ in range(count):
        env.append_transform(Transform())
    return env


def steps_per_second(env: EnvBase, steps: int) -> float:
    policy = ReplayActions(env, steps)
    start = time.process_time()
    env.rollout(steps, policy, break_when_any_done=False)
    return steps / (time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per env and round")
    parser.add_argument("--rounds", type=int, default=9)
    args = parser.parse_args()
    torch.set_num_threads(1)

    envs = {
        "plain": DMControlEnv("finger", "spin"),
        "flat": make_dmc_env("finger", "spin"),
        "no-ops": no_op_transforms(make_dmc_env("finger", "spin"), count=4),
        "perturbed": apply_perturbations(
            make_dmc_env("finger", "spin"),
            obs_noise_std=0.1,
            action_noise_std=0.1,
            mass_scale=[0.5, 1.5],
            distractor_dim=8,
        ),
    }
    for env in envs.values():
        env.set_seed(0)
        steps_per_second(env, 200)  # warm-up
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(args.rounds):
        for name, env in envs.items():
            rates[name].append(steps_per_second(env, args.steps))

    print(f"finger_spin, {args.rounds} rounds of {args.steps} steps, median round")
    for name, values in rates.items():
        rate = statistics.median(values)
        print(f"  {name:10s} {rate:7.0f} steps/s  {1e6 / rate:6.1f} us/step")
    # Ratios are taken within each round, where the envs ran back to back.
    for base in ("plain", "flat", "no-ops"):
        ratio = statistics.median(
            perturbed / reference
            for perturbed, reference in zip(rates["perturbed"], rates[base], strict=True)
        )
        print(
            f"  perturbed / {base:6s}: speed ratio {ratio:.3f}, "
            f"overhead {1 / ratio - 1:+.1%} per step"
        )


if __name__ == "__main__":
    main()
