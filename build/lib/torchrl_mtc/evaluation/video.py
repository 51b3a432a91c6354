"""MP4 videos of deterministic evaluation episodes, rendered offscreen from the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mtc.envs._mujoco import simulator_env


class MujocoFrames:
    """Renders RGB frames of the MuJoCo simulation behind a TorchRL env (``MUJOCO_GL=egl`` headless).

    dm_control envs render through their ``physics``; gymnasium MuJoCo and Meta-World envs
    through a :class:`mujoco.Renderer` on their model and data.

    Args:
        env: an unbatched dm_control or gymnasium MuJoCo env (transforms allowed).
        height, width: frame size in pixels.
        camera: camera index (``-1``: the free camera, also used for a model without cameras).
    """

    def __init__(self, env: EnvBase, height: int = 240, width: int = 320, camera: int = 0) -> None:
        self.simulator = simulator_env(env)
        self.height, self.width, self.camera = height, width, camera
        self._renderer: Any = None
        physics = getattr(self.simulator, "physics", None)
        if physics is None:
            import mujoco

            unwrapped = getattr(self.simulator, "unwrapped", self.simulator)
            if not isinstance(getattr(unwrapped, "model", None), mujoco.MjModel):
                raise TypeError(f"{type(self.simulator).__name__} is not simulated by MuJoCo: nothing to render.")
            self._renderer = mujoco.Renderer(unwrapped.model, height, width)
            self._data = unwrapped.data
            if camera >= unwrapped.model.ncam:
                self.camera = -1

    def __call__(self) -> np.ndarray:
        """The current frame, uint8 ``[height, width, 3]``."""
        if self._renderer is None:
            return self.simulator.physics.render(self.height, self.width, camera_id=self.camera)
        self._renderer.update_scene(self._data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()


@torch.no_grad()
def record_episode(
    policy: TensorDictModuleBase,
    env: EnvBase,
    path: str | Path,
    max_steps: int,
    *,
    fps: int = 30,
    height: int = 240,
    width: int = 320,
    camera: int = 0,
) -> tuple[Path, float]:
    """Runs one deterministic episode of ``policy`` in ``env`` and writes it as an MP4 at ``path``.

    Returns ``(path, episode return)``. Needs ``imageio`` with its ffmpeg plugin
    (``pip install imageio-ffmpeg``).
    """
    import imageio.v2 as imageio

    frames = MujocoFrames(env, height, width, camera)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    total = 0.0
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC), imageio.get_writer(
            path, fps=fps, codec="libx264", macro_block_size=8
        ) as writer:
            tensordict = env.reset()
            writer.append_data(frames())
            for _ in range(max_steps):
                tensordict = env.step(policy(tensordict))
                writer.append_data(frames())
                total += float(tensordict["next", "reward"].sum())
                if tensordict["next", "done"].any():
                    break
                tensordict = env.step_mdp(tensordict)
    finally:
        frames.close()
    return path, total


def read_video_frames(path: str | Path, steps: list[int] | tuple[int, ...]) -> np.ndarray:
    """The frames of an episode video (``record_episode``) at the given time steps, ``[n, H, W, 3]``.

    Frame ``t`` of such a video shows the state after ``t`` steps (frame 0: the reset).

    Raises:
        ValueError: for a negative step, or a step past the end of the video.
    """
    import imageio.v2 as imageio

    wanted = sorted(set(steps))
    if not wanted or wanted[0] < 0:
        raise ValueError(f"steps must be non-negative frame indices, got {list(steps)}.")
    found: dict[int, np.ndarray] = {}
    count = 0
    reader = imageio.get_reader(path)
    try:
        for count, frame in enumerate(reader, start=1):
            if count - 1 in wanted:
                found[count - 1] = np.asarray(frame)
            if count > wanted[-1]:
                break
    finally:
        reader.close()
    missing = [step for step in wanted if step not in found]
    if missing:
        raise ValueError(f"{path} has {count} frames: no frame at steps {missing}.")
    return np.stack([found[step] for step in steps])
