"""DeepMind Control from pixels, the PlaNet benchmark way: 84x84 RGB, 3 stacked frames, action repeat.

With action repeat k, only the frame the agent observes is rendered: the k - 1 intermediate
control steps run the physics alone. Rendering dominates the cost of a pixel step (software EGL
renders an 84x84 frame in 15-35 ms here, a control step takes about 0.1 ms), so TorchRL's
``frame_skip`` on a pixel env, which renders after every inner step, is about k times slower
(``benchmarks/pixel_env_speed.py``).
"""

from __future__ import annotations

import numpy as np
from dm_control.rl import control
from dm_control.suite.wrappers import pixels
from dm_env import TimeStep
from torchrl.envs import (
    CatFrames,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    PermuteTransform,
    TransformedEnv,
)

from torchrl_mtc.envs._validation import check_dmc_task

#: Action repeat per domain of the PlaNet benchmark (Hafner et al., 2019), used by SAC-AE,
#: CURL, DrQ, RPC and MTC on the image-based DMC tasks.
PLANET_ACTION_REPEAT: dict[str, int] = {
    "cartpole": 8,
    "finger": 2,
    "walker": 2,
    "cheetah": 4,
    "ball_in_cup": 4,
    "reacher": 4,
}


class ActionRepeatPixels(pixels.Wrapper):
    """dm_control pixel wrapper that repeats each action and renders once, after the last repeat.

    Each ``step`` runs the wrapped task's ``step`` up to ``action_repeat`` times (task hooks,
    physics substeps and the time limit all apply), sums the rewards, multiplies the discounts,
    stops early when the episode ends, and renders the final state only. A TorchRL
    ``DMControlWrapper`` accepts it as a pixel environment.

    Args:
        env: a ``dm_control.rl.control.Environment`` (e.g. ``suite.load(...)``).
        action_repeat: control steps per agent step.
        render_kwargs: arguments of ``physics.render`` (``height``, ``width``, ``camera_id``).
        pixels_only: drop the state observations.

    Examples:
        >>> import numpy as np
        >>> from dm_control import suite
        >>> env = ActionRepeatPixels(suite.load("cartpole", "swingup"), 8,
        ...                          render_kwargs={"height": 84, "width": 84, "camera_id": 0})
        >>> _ = env.reset()
        >>> env.step(np.zeros(1)).observation["pixels"].shape
        (84, 84, 3)
    """

    def __init__(
        self,
        env: control.Environment,
        action_repeat: int,
        *,
        render_kwargs: dict | None = None,
        pixels_only: bool = True,
    ) -> None:
        if (
            not isinstance(action_repeat, int)
            or isinstance(action_repeat, bool)
            or action_repeat < 1
        ):
            raise ValueError(f"action_repeat must be a positive integer, got {action_repeat!r}.")
        super().__init__(env, pixels_only=pixels_only, render_kwargs=render_kwargs)
        self.action_repeat = action_repeat

    def step(self, action: np.ndarray) -> TimeStep:
        reward = 0.0
        discount = 1.0
        for _ in range(self.action_repeat):
            time_step = self._env.step(action)
            reward += time_step.reward or 0.0
            discount *= 1.0 if time_step.discount is None else time_step.discount
            if time_step.last():
                break
        return self._add_pixel_observation(time_step._replace(reward=reward, discount=discount))


def make_dmc_pixel_env(
    domain: str,
    task: str,
    seed: int = 0,
    frame_stack: int = 3,
    action_repeat: int | None = None,
    image_size: int = 84,
    camera_id: int = 0,
) -> TransformedEnv:
    """A DMC task observed through ``frame_stack`` stacked RGB frames, with render-once action repeat.

    ``"pixels"`` is uint8 ``[3 * frame_stack, image_size, image_size]``, channels-first, oldest
    frame first: channels ``[-3:]`` are the newest frame. At reset the stack holds copies of the
    first frame (``CatFrames``' ``"same"`` padding). Rewards (summed over the repeats) and
    actions are float32. An episode is dm_control's 1000 control steps, i.e.
    ``1000 / action_repeat`` agent steps, and ends truncated (not terminated) for these tasks.

    Args:
        domain: dm_control domain, e.g. ``"cartpole"``.
        task: task of that domain, e.g. ``"swingup"``.
        seed: seed of the task's RNG (initial states).
        frame_stack: number of stacked frames.
        action_repeat: control steps per agent step; defaults to
            ``PLANET_ACTION_REPEAT[domain]``.
        image_size: height and width of the rendered frames.
        camera_id: camera rendering the frames.

    Raises:
        ValueError: for an unknown task, or an unknown domain without ``action_repeat``.

    Examples:
        >>> env = make_dmc_pixel_env("cartpole", "swingup")
        >>> spec = env.observation_spec["pixels"]
        >>> spec.shape, spec.dtype
        (torch.Size([9, 84, 84]), torch.uint8)
        >>> env.base_env._env.action_repeat
        8
    """
    from dm_control import suite

    check_dmc_task(domain, task)
    if action_repeat is None:
        if domain not in PLANET_ACTION_REPEAT:
            raise ValueError(
                f"no PlaNet action repeat for domain {domain!r} (known: {sorted(PLANET_ACTION_REPEAT)}); "
                "pass action_repeat."
            )
        action_repeat = PLANET_ACTION_REPEAT[domain]
    if not isinstance(frame_stack, int) or isinstance(frame_stack, bool) or frame_stack < 1:
        raise ValueError(f"frame_stack must be a positive integer, got {frame_stack!r}.")
    render_kwargs = {"height": image_size, "width": image_size, "camera_id": camera_id}
    base = DMControlWrapper(
        ActionRepeatPixels(suite.load(domain, task), action_repeat, render_kwargs=render_kwargs)
    )
    base.set_seed(seed)
    return TransformedEnv(
        base,
        Compose(
            PermuteTransform((-1, -3, -2), in_keys=["pixels"]),
            CatFrames(frame_stack, dim=-3, in_keys=["pixels"]),
            DoubleToFloat(),
        ),
    )
