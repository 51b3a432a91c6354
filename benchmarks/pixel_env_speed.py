"""Agent steps per second of DMC pixel envs with render-once action repeat vs rendering every repeat.

Both envs observe 84x84 RGB from camera 0 through the same transforms (channels-first, 3
stacked frames, float32 rewards and actions) with the PlaNet action repeat of the domain:

* ``render-once``: :func:`torchrl_mtc.envs.pixels.make_dmc_pixel_env`, which runs the
  repeated control steps without rendering and renders the observed frame only;
* ``render-every``: TorchRL's ``frame_skip`` on a dm_control pixel env, which renders after
  every control step and discards all but the last frame.

Both run in this process on random actions, alternately, ``--repeats`` times each; the best
run of each is kept, which filters out the moments where other jobs take the CPUs. One torch
thread: the frame-stacking copies are tiny, and a contended intra-op thread pool only adds noise.

    MUJOCO_GL=egl python benchmarks/pixel_env_speed.py
    MUJOCO_GL=egl python benchmarks/pixel_env_speed.py --tasks cartpole/swingup --steps 200
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from dm_control import suite  # noqa: E402
from dm_control.suite.wrappers import pixels  # noqa: E402
from torchrl.envs import (  # noqa: E402
    CatFrames,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    EnvBase,
    PermuteTransform,
    TransformedEnv,
)

from torchrl_mtc.envs.pixels import PLANET_ACTION_REPEAT, make_dmc_pixel_env  # noqa: E402


def render_every_env(domain: str, task: str, action_repeat: int) -> TransformedEnv:
    """The same observations as ``make_dmc_pixel_env``, with TorchRL's rendering ``frame_skip``."""
    render_kwargs = {"height": 84, "width": 84, "camera_id": 0}
    base = DMControlWrapper(
        pixels.Wrapper(suite.load(domain, task), render_kwargs=render_kwargs),
        frame_skip=action_repeat,
    )
    base.set_seed(0)
    return TransformedEnv(
        base,
        Compose(
            PermuteTransform((-1, -3, -2), in_keys=["pixels"]),
            CatFrames(3, dim=-3, in_keys=["pixels"]),
            DoubleToFloat(),
        ),
    )


def agent_steps_per_second(env: EnvBase, steps: int) -> float:
    env.rollout(3)
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--tasks",
        nargs="+",
        default=["cartpole/swingup", "cheetah/run", "finger/spin"],
        help="domain/task pairs",
    )
    parser.add_argument("--steps", type=int, default=40, help="timed agent steps per run")
    parser.add_argument(
        "--repeats", type=int, default=3, help="alternating runs per env; best kept"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)

    print(f"{'task':<20} {'repeat':>6} {'render-once':>12} {'render-every':>13} {'ratio':>6}")
    for name in args.tasks:
        domain, task = name.split("/")
        repeat = PLANET_ACTION_REPEAT[domain]
        envs = {
            "once": make_dmc_pixel_env(domain, task),
            "every": render_every_env(domain, task, repeat),
        }
        best = {key: 0.0 for key in envs}
        for _ in range(args.repeats):
            for key, env in envs.items():
                best[key] = max(best[key], agent_steps_per_second(env, args.steps))
        once, every = best["once"], best["every"]
        print(f"{name:<20} {repeat:>6} {once:>12.1f} {every:>13.1f} {once / every:>6.2f}")
    print(
        "(agent steps/s, best of the alternating runs; an agent step is `repeat` control steps; "
        "ratio = render-once / render-every)"
    )


if __name__ == "__main__":
    main()
