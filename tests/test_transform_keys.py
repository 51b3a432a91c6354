"""The default ``in_keys`` of the observation perturbations: resolved when they join the env,
and limited to the observations of the world (no reward accumulator, no executed action)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from torchrl.envs import (  # noqa: E402
    Compose,
    DMControlEnv,
    EnvBase,
    ParallelEnv,
    RewardSum,
    SerialEnv,
    TargetReturn,
    Transform,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_mtc.envs import (  # noqa: E402
    ActionDelay,
    ActionNoise,
    DroppedActions,
    DroppedObservations,
    ObservationDelay,
    ObservationNoise,
    StuckObservations,
    make_dmc_env,
    make_gym_env,
)

# Strong enough that every step changes what they touch.
OBSERVATION_TRANSFORMS: dict[str, Callable[..., Transform]] = {
    "noise": lambda **keys: ObservationNoise(0.5, **keys),
    "dropped": lambda **keys: DroppedObservations(1.0, **keys),
    "stuck": lambda **keys: StuckObservations(1.0, **keys),
    "delay": lambda **keys: ObservationDelay(2, **keys),
}

ENVS: dict[str, tuple[Callable[[], EnvBase], list[str]]] = {
    "dm_control": (lambda: DMControlEnv("cartpole", "swingup"), ["position", "velocity"]),
    # DoubleToFloat reads the reward too, but writes "observation" from the observation.
    "make_dmc_env": (lambda: make_dmc_env("cartpole", "swingup", seed=0), ["observation"]),
    "gym": (lambda: make_gym_env("InvertedPendulum-v5", seed=0), ["observation"]),
}


def cartpole() -> DMControlEnv:
    return DMControlEnv("cartpole", "swingup")


def rollout(env: EnvBase, steps: int = 6, seed: int = 0) -> TensorDictBase:
    """Seeds ``env`` and rolls it out with fixed actions in [-1, 1], a different one each step."""
    actions = torch.linspace(-1, 1, steps, dtype=env.action_spec.dtype)
    actions = actions.reshape(steps, *(1,) * len(env.action_spec.shape))
    actions = actions.expand(steps, *env.action_spec.shape)
    step = iter(actions)
    env.set_seed(seed)
    return env.rollout(steps, lambda td: td.set("action", next(step)), break_when_any_done=False)


@pytest.mark.parametrize("name", list(OBSERVATION_TRANSFORMS))
@pytest.mark.parametrize("family", list(ENVS))
def test_default_in_keys_are_the_observations_right_after_appending(family, name):
    make, observations = ENVS[family]
    appended = OBSERVATION_TRANSFORMS[name]()
    make().append_transform(appended)
    assert appended.in_keys == appended.out_keys == observations

    constructed = OBSERVATION_TRANSFORMS[name]()
    TransformedEnv(make(), constructed, auto_unwrap=True)
    assert constructed.in_keys == observations

    composed = OBSERVATION_TRANSFORMS[name]()
    compose = Compose(RewardSum(), composed)
    assert composed.in_keys == []  # no env yet, hence no observation spec
    env = TransformedEnv(make(), compose, auto_unwrap=True)
    assert composed.in_keys == observations
    check_env_specs(env, seed=0)
    assert composed.in_keys == observations  # set_seed, specs and rollouts keep them


REWARD_TRANSFORMS: dict[str, Callable[[EnvBase], EnvBase]] = {
    "RewardSum": lambda env: TransformedEnv(env, RewardSum()),
    "RewardSum and TargetReturn": lambda env: TransformedEnv(
        env, Compose(RewardSum(), TargetReturn(100.0))
    ),
    "RewardSum in a wrapped env": lambda env: TransformedEnv(
        TransformedEnv(env, RewardSum()), auto_unwrap=False
    ),
}


@pytest.mark.parametrize("name", list(OBSERVATION_TRANSFORMS))
@pytest.mark.parametrize("where", list(REWARD_TRANSFORMS))
def test_default_in_keys_leave_reward_accumulators_alone(where, name):
    env = REWARD_TRANSFORMS[where](cartpole())
    transform = OBSERVATION_TRANSFORMS[name]()
    env.append_transform(transform)
    assert transform.in_keys == ["position", "velocity"]
    check_env_specs(env, seed=0)
    perturbed, clean = rollout(env), rollout(REWARD_TRANSFORMS[where](cartpole()))
    assert not torch.equal(perturbed["next", "position"], clean["next", "position"])
    assert torch.equal(perturbed["next", "reward"].cumsum(0), perturbed["next", "episode_reward"])
    if "target_return" in clean["next"].keys():
        assert torch.equal(perturbed["next", "target_return"], clean["next", "target_return"])


ACTION_TRANSFORMS: dict[str, Callable[[], Transform]] = {
    "ActionNoise": lambda: ActionNoise(0.3, executed_action_key="executed_action"),
    "ActionDelay": lambda: ActionDelay(1, executed_action_key="executed_action"),
    "DroppedActions": lambda: DroppedActions(0.5, executed_action_key=("record", "executed")),
}


@pytest.mark.parametrize("name", list(OBSERVATION_TRANSFORMS))
@pytest.mark.parametrize("action", list(ACTION_TRANSFORMS))
def test_default_in_keys_leave_the_executed_action_alone(action, name):
    recorder = ACTION_TRANSFORMS[action]()
    env = TransformedEnv(cartpole(), recorder)
    transform = OBSERVATION_TRANSFORMS[name]()
    env.append_transform(transform)
    assert transform.in_keys == ["position", "velocity"]
    check_env_specs(env, seed=0)
    perturbed = rollout(env)
    clean = rollout(TransformedEnv(cartpole(), ACTION_TRANSFORMS[action]()))
    assert not torch.equal(perturbed["next", "position"], clean["next", "position"])
    key = ("next", recorder.executed_action_key)
    # The recorder draws from its own generator, seeded alike: the same executed actions.
    assert torch.equal(perturbed[key], clean[key])
    assert not torch.equal(perturbed[key], perturbed["action"])


@pytest.mark.parametrize("name", list(OBSERVATION_TRANSFORMS))
def test_explicit_in_keys_are_kept_as_given(name):
    env = TransformedEnv(cartpole(), Compose(RewardSum(), ActionDelay(1, executed_action_key="e")))
    transform = OBSERVATION_TRANSFORMS[name](in_keys=["episode_reward", "e"])
    env.append_transform(transform)
    assert transform.in_keys == transform.out_keys == ["episode_reward", "e"]
    perturbed = rollout(env)
    assert not torch.equal(
        perturbed["next", "reward"].cumsum(0), perturbed["next", "episode_reward"]
    )
    assert not torch.equal(perturbed["next", "e"][1:], perturbed["action"][:-1])
    renamed = OBSERVATION_TRANSFORMS[name](in_keys=["velocity"], out_keys=["seen"])
    TransformedEnv(cartpole(), renamed)
    assert (renamed.in_keys, renamed.out_keys) == (["velocity"], ["seen"])


def cartpole_with_returns() -> TransformedEnv:
    return TransformedEnv(cartpole(), Compose(RewardSum(), ObservationNoise(0.5)))


def test_default_in_keys_inside_and_outside_a_serial_env():
    inside = SerialEnv(2, cartpole_with_returns)
    check_env_specs(inside, seed=0)
    returns = rollout(inside)["next"]
    assert torch.equal(returns["reward"].cumsum(1), returns["episode_reward"])

    outside = TransformedEnv(SerialEnv(2, cartpole), RewardSum())
    transform = StuckObservations(1.0)
    outside.append_transform(transform)
    assert transform.in_keys == ["position", "velocity"]
    check_env_specs(outside, seed=0)
    stuck = rollout(outside)
    assert torch.equal(stuck["next", "reward"].cumsum(1), stuck["next", "episode_reward"])
    assert (stuck["next", "velocity"] == stuck["velocity"][:, :1]).all()


@pytest.mark.slow
def test_default_in_keys_inside_a_parallel_env():
    env = ParallelEnv(2, cartpole_with_returns)
    try:
        check_env_specs(env, seed=0)
        returns = rollout(env)["next"]
    finally:
        env.close()
    assert torch.equal(returns["reward"].cumsum(1), returns["episode_reward"])
