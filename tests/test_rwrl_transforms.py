"""The Real-World RL suite's perturbations on real envs: delays, dropped, stuck and repeated
values, physics scheduled during an episode, their sweeps and their place in apply_perturbations."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import doctest  # noqa: E402
import math  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Composite, Unbounded  # noqa: E402
from torchrl.envs import ParallelEnv, SerialEnv, Transform, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

from tests._rollouts import ReplayActions, random_actions, replay  # noqa: E402
from tests.test_evaluation import _recipe, _rows, trained_run  # noqa: E402, F401
from torchrl_mtc.envs import (  # noqa: E402
    ENV_SUITES,
    RWRL_SWEEPS,
    ActionDelay,
    ActionNoise,
    DroppedActions,
    DroppedObservations,
    MassScaling,
    ObservationDelay,
    ObservationNoise,
    RepeatedActions,
    ScheduledDampingScaling,
    ScheduledFrictionScaling,
    ScheduledMassScaling,
    ScheduledPhysicsScaling,
    StuckActions,
    StuckObservations,
    apply_perturbations,
    corruption,
    delays,
    env_suite,
    find_mujoco_model,
    make_dmc_env,
    make_env,
    make_gym_env,
    scheduled_physics,
)
from torchrl_mtc.evaluation import robustness_sweep  # noqa: E402


def cartpole() -> TransformedEnv:
    return make_dmc_env("cartpole", "swingup", seed=0)


def walker() -> TransformedEnv:
    return make_dmc_env("walker", "walk", seed=0)


def pendulum() -> TransformedEnv:
    return make_gym_env("InvertedPendulum-v5", seed=0)  # ends after 15-20 random steps


FAMILIES = {"dmc": cartpole, "gym": pendulum}


class InPlaceActions(ReplayActions):
    """Replays fixed actions through one buffer, as the shared memory of ``ParallelEnv`` does."""

    def __init__(self, actions: torch.Tensor) -> None:
        super().__init__(actions)
        self.buffer = torch.empty_like(actions[0])

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.buffer.copy_(self.actions[self.step])
        self.step += 1
        return tensordict.set("action", self.buffer)


def sequence(rollout: TensorDictBase, key: str = "observation") -> torch.Tensor:
    """``key`` at reset, then after each step."""
    return torch.cat([rollout[key][:1], rollout["next", key]])


def repeats(values: torch.Tensor) -> torch.Tensor:
    """Whether each value equals the one before. The first counts as repeating: a stuck value
    may start there, at itself, unseen, so that the run from it is cut short."""
    return torch.cat([torch.ones_like(values[:1], dtype=torch.bool), values[1:] == values[:-1]])


def interior_runs(mask: torch.Tensor) -> list[int]:
    """Lengths of the runs of ``True`` along the first dimension, column by column, left out
    the runs that touch the first or last row (they may be cut short)."""
    lengths = []
    for column in mask.reshape(len(mask), -1).T.tolist():
        start = None
        for index, value in enumerate(column):
            if value and start is None:
                start = index
            elif not value and start is not None:
                if start > 0:
                    lengths.append(index - start)
                start = None
    return lengths


class ModelProbe(Transform):
    """Test probe: reports an array of the simulator's MuJoCo model as an observation entry."""

    def __init__(self, attribute: str) -> None:
        super().__init__()
        self.attribute = attribute

    def _values(self) -> np.ndarray:
        return getattr(find_mujoco_model(self.container), self.attribute)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict.set(self.attribute, torch.from_numpy(self._values().copy()))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.attribute] = Unbounded(
            shape=self._values().shape, dtype=torch.float64
        )
        return observation_spec


# ------------------------------------------------------------------------------------ delays


@pytest.mark.parametrize("steps", [1, 3])
@pytest.mark.parametrize("family", list(FAMILIES))
def test_observation_delay_returns_the_observation_of_k_steps_ago(family, steps):
    make = FAMILIES[family]
    delayed_env, clean_env = make().append_transform(ObservationDelay(steps)), make()
    actions = random_actions(clean_env, 40)
    for seed in (0, 1):  # the second episode must start from a refilled queue
        delayed, clean = replay(delayed_env, seed, actions), replay(clean_env, seed, actions)
        assert delayed.shape == clean.shape and delayed.shape[0] > steps
        true = sequence(clean)
        lagged = true[(torch.arange(len(true)) - steps).clamp(min=0)]
        assert torch.equal(sequence(delayed), lagged)
        assert torch.equal(delayed["next", "reward"], clean["next", "reward"])


@pytest.mark.parametrize("family", list(FAMILIES))
def test_action_delay_executes_the_action_of_k_steps_ago_zeros_first(family):
    make, steps = FAMILIES[family], 2
    env = make().append_transform(ActionDelay(steps, executed_action_key="executed_action"))
    actions = random_actions(env, 30)
    delayed = replay(env, 3, actions)
    length = delayed.shape[0]
    expected = torch.cat([torch.zeros(steps, *actions.shape[1:]), actions])[:length]
    assert torch.equal(delayed["action"], actions[:length])  # the policy's own action
    assert torch.equal(delayed["next", "executed_action"], expected)
    assert (delayed["executed_action"][0] == 0).all()
    # The undelayed twin fed the hand-shifted actions goes through the same states.
    twin = replay(make(), 3, expected)
    assert torch.equal(sequence(delayed), sequence(twin))


def test_delays_of_zero_are_the_identity():
    actions = random_actions(cartpole(), 20)
    clean = replay(cartpole(), 0, actions)
    env = cartpole().append_transform(ObservationDelay(0)).append_transform(ActionDelay(0))
    assert (replay(env, 0, actions) == clean).all()


def test_delays_on_a_batched_env_restart_only_the_reset_envs():
    env = TransformedEnv(SerialEnv(2, cartpole))
    env.append_transform(ObservationDelay(2, in_keys=["observation"], out_keys=["delayed"]))
    env.append_transform(ActionDelay(1, executed_action_key="executed_action"))
    check_env_specs(env, seed=0)
    env.set_seed(0)
    tensordict = env.reset()
    history = [tensordict["observation"]]
    actions = random_actions(env, 8)
    for step in range(4):
        tensordict = env.step(tensordict.set("action", actions[step]))
        history.append(tensordict["next", "observation"])
        assert torch.equal(tensordict["next", "delayed"], history[max(step - 1, 0)])
        tensordict = step_mdp(tensordict)
    partial = TensorDict(_reset=torch.tensor([[True], [False]]), batch_size=[2])
    tensordict = env.reset(partial.update(tensordict.select("observation", "delayed")))
    first = tensordict["observation"][0]
    for step in range(4, 7):
        tensordict = env.step(tensordict.set("action", actions[step]))
        history.append(tensordict["next", "observation"])
        delayed, executed = tensordict["next", "delayed"], tensordict["next", "executed_action"]
        # env 0 restarted: its own first observation, then zeros as its first action;
        if step < 6:
            assert torch.equal(delayed[0], first)
        if step == 4:
            assert (executed[0] == 0).all()
        # env 1 runs on with its queues.
        assert torch.equal(delayed[1], history[step - 1][1])
        assert torch.equal(executed[1], actions[step - 1][1])
        tensordict = step_mdp(tensordict)
    env.close()


def test_every_transform_works_on_the_batch_of_a_batched_env():
    env = TransformedEnv(SerialEnv(2, cartpole))
    for transform in (
        DroppedObservations(0.3, 2),
        StuckObservations(0.3, 2),
        ObservationDelay(2),
        RepeatedActions(0.5, 1),
        StuckActions(0.3, 2),
        DroppedActions(0.3, 2, executed_action_key="executed_action"),
        ActionDelay(1),
    ):
        env.append_transform(transform)
    check_env_specs(env, seed=0)
    rollout = env.rollout(30, break_when_any_done=False)
    assert rollout["next", "observation"].shape == (2, 30, 5)
    # Each env of the batch draws its own corruptions.
    dropped = rollout["next", "executed_action"] == 0
    assert dropped.any() and not torch.equal(dropped[0], dropped[1])
    partial = TensorDict(_reset=torch.tensor([[False], [True]]), batch_size=[2])
    tensordict = env.reset(partial.update(step_mdp(rollout[:, -1]).select("observation")))
    assert torch.equal(tensordict["observation"][0], rollout[0, -1]["next", "observation"])
    assert env.rollout(5, tensordict=tensordict, auto_reset=False).shape == (2, 5)
    env.close()


# -------------------------------------------------------------------- dropped and stuck values


def test_dropped_observations_of_probability_one_are_zeros_and_of_zero_the_identity():
    actions = random_actions(cartpole(), 20)
    zeros = replay(cartpole().append_transform(DroppedObservations(1.0)), 0, actions)
    assert (sequence(zeros) == 0).all()
    clean = replay(cartpole(), 0, actions)
    assert (
        replay(cartpole().append_transform(DroppedObservations(0.0)), 0, actions) == clean
    ).all()


def test_dropped_observations_last_their_duration():
    probability, duration = 0.3, 3
    env = walker().append_transform(DroppedObservations(probability, duration))
    actions = random_actions(env, 300)
    dropped = replay(env, 0, actions)["next", "observation"]
    clean = replay(walker(), 0, actions)["next", "observation"]
    assert (clean != 0).all()
    zero = dropped == 0
    assert torch.equal(dropped[~zero], clean[~zero])
    lengths = interior_runs(zero)
    assert duration in lengths and all(length % duration == 0 for length in lengths)
    # Drops of `duration` values, each started with `probability` after an idle value.
    expected = probability * duration / (1 - probability + probability * duration)
    assert zero.float().mean().item() == pytest.approx(expected, abs=0.05)


def test_stuck_observations_hold_their_value_for_the_duration():
    probability, duration = 0.3, 3
    env = walker().append_transform(StuckObservations(probability, duration))
    actions = random_actions(env, 300)
    shown = sequence(replay(env, 0, actions))
    true = sequence(replay(walker(), 0, actions))
    assert (true[1:] != true[:-1]).all()  # the real values move at every step
    held = repeats(shown)
    assert torch.equal(shown[0], true[0]) and torch.equal(shown[~held], true[~held])
    lengths = interior_runs(held)
    assert duration in lengths and all(length % duration == 0 for length in lengths)
    expected = probability * duration / (1 - probability + probability * duration)
    assert held[1:].float().mean().item() == pytest.approx(expected, abs=0.05)


def test_stuck_observations_of_probability_one_freeze_at_reset_and_of_zero_are_the_identity():
    actions = random_actions(cartpole(), 20)
    frozen = sequence(replay(cartpole().append_transform(StuckObservations(1.0, 4)), 0, actions))
    assert (frozen == frozen[0]).all()
    clean = replay(cartpole(), 0, actions)
    assert (replay(cartpole().append_transform(StuckObservations(0.0)), 0, actions) == clean).all()


@pytest.mark.parametrize("duration", [1, 3])
def test_stuck_values_start_at_the_first_value_of_an_episode_as_in_the_suite(duration):
    # The suite draws a stick at every value, the first included, where it sticks at itself:
    # a stick from there holds the second value too when it lasts two values or more.
    probability, episodes = 0.5, 200
    env = walker()
    env.append_transform(
        StuckObservations(probability, duration, in_keys=["observation"], out_keys=["seen"])
    )
    env.append_transform(StuckActions(probability, duration, executed_action_key="executed"))
    env.set_seed(0)
    actions = random_actions(env, 2 * episodes).reshape(episodes, 2, -1)
    observations_stuck, actions_stuck = [], []
    for first_action, second_action in actions:
        reset = env.reset()
        first = env.step(reset.set("action", first_action))["next"]
        second = env.step(first.clone().set("action", second_action))["next"]
        assert torch.equal(reset["seen"], reset["observation"])
        assert torch.equal(first["executed"], first_action)
        true, seen = first["observation"], first["seen"]
        assert (true != reset["observation"]).all()  # a stuck value shows
        stuck = seen != true
        assert torch.equal(seen[stuck], reset["observation"][stuck])
        observations_stuck.append(stuck)
        stuck = second["executed"] != second_action
        assert torch.equal(second["executed"][stuck], first_action[stuck])
        actions_stuck.append(stuck)
    env.close()
    expected = probability + (1 - probability) * probability if duration > 1 else probability
    observed = torch.stack(observations_stuck).float().mean().item()  # 200 x 24 entries
    assert observed == pytest.approx(expected, abs=0.03)
    executed = torch.stack(actions_stuck).float().mean().item()  # 200 x 6 entries
    assert executed == pytest.approx(expected, abs=0.04)


@pytest.mark.parametrize("make", [DroppedActions, StuckActions], ids=["dropped", "stuck"])
def test_corrupted_actions_are_what_the_env_executes(make):
    duration = 2
    env = walker().append_transform(make(0.3, duration, executed_action_key="executed_action"))
    actions = random_actions(env, 200)
    rollout = replay(env, 0, actions)
    executed = rollout["next", "executed_action"]
    assert torch.equal(rollout["action"], actions)  # the policy's own action
    # The clean twin fed the recorded executed actions goes through the same states.
    assert torch.equal(sequence(rollout), sequence(replay(walker(), 0, executed)))
    corrupted = executed == 0 if make is DroppedActions else repeats(executed)
    if make is StuckActions:
        assert torch.equal(executed[0], actions[0])
    assert torch.equal(executed[~corrupted], actions[~corrupted])
    lengths = interior_runs(corrupted)
    assert duration in lengths and all(length % duration == 0 for length in lengths)


def test_stuck_actions_on_a_partial_reset_hold_the_first_action_of_the_reset_envs():
    env = TransformedEnv(SerialEnv(2, cartpole), StuckActions(1.0, executed_action_key="e"))
    env.set_seed(0)
    actions = random_actions(env, 6)
    tensordict = env.reset()
    executed = []
    for step, action in enumerate(actions):
        if step == 3:
            partial = TensorDict(_reset=torch.tensor([[False], [True]]), batch_size=[2])
            tensordict = env.reset(partial.update(tensordict))
        tensordict = env.step(tensordict.set("action", action))
        executed.append(tensordict["next", "e"])
        tensordict = step_mdp(tensordict)
    env.close()
    executed = torch.stack(executed)
    assert (executed[:, 0] == actions[0, 0]).all()  # env 0 runs on, held at its first action
    assert (executed[:3, 1] == actions[0, 1]).all()
    assert (executed[3:, 1] == actions[3, 1]).all()  # env 1 restarted: held at its new first


def test_corrupted_actions_of_probability_one_and_zero():
    actions = random_actions(cartpole(), 20)
    dropped = replay(
        cartpole().append_transform(DroppedActions(1.0, executed_action_key="e")), 0, actions
    )
    assert (dropped["next", "e"] == 0).all()
    stuck = cartpole().append_transform(StuckActions(1.0, executed_action_key="e"))
    # The held value is a copy, not the buffer the policy writes its next action into.
    stuck = stuck.rollout(20, InPlaceActions(actions))
    assert (stuck["next", "e"][1:] == actions[0]).all()  # the first step is the policy's
    clean = replay(cartpole(), 0, actions)
    for make in (DroppedActions, StuckActions, RepeatedActions):
        assert (replay(cartpole().append_transform(make(0.0)), 0, actions) == clean).all()


# ------------------------------------------------------------------------------ repeated actions


def test_repeated_actions_of_probability_one_hold_each_action_duration_plus_one_steps():
    env = cartpole().append_transform(
        RepeatedActions(1.0, 2, executed_action_key="executed_action")
    )
    actions = random_actions(env, 12)
    rollout = replay(env, 0, actions)
    expected = actions[torch.arange(12) // 3 * 3]  # a0 a0 a0 a3 a3 a3 ...
    assert torch.equal(rollout["next", "executed_action"], expected)
    assert torch.equal(sequence(rollout), sequence(replay(cartpole(), 0, expected)))
    # The held action is a copy, not the buffer the policy writes its next action into (the
    # first step's record is that buffer itself, as every passed-through action is).
    env.set_seed(0)
    from_buffer = env.rollout(12, InPlaceActions(actions))
    assert torch.equal(from_buffer["next", "executed_action"][1:], expected[1:])


def test_repeated_actions_repeat_the_previous_action_with_their_probability():
    probability = 0.5
    env = walker().append_transform(RepeatedActions(probability, 1, executed_action_key="e"))
    actions = random_actions(env, 400)
    executed = replay(env, 0, actions)["next", "e"]
    repeated = torch.cat([torch.tensor([False]), (executed[1:] == executed[:-1]).all(-1)])
    assert torch.equal(executed[~repeated], actions[~repeated])
    assert not (repeated[1:] & repeated[:-1]).any()  # a fresh action follows every repetition
    expected = probability / (1 + probability)
    assert repeated.float().mean().item() == pytest.approx(expected, abs=0.06)


# ----------------------------------------------------------------------------- scheduled physics


@pytest.mark.parametrize(
    ("make", "attribute"),
    [
        (ScheduledMassScaling, "body_mass"),
        (ScheduledFrictionScaling, "geom_friction"),
        (ScheduledDampingScaling, "dof_damping"),
    ],
    ids=["mass", "friction", "damping"],
)
def test_sine_schedule_follows_its_formula_and_close_restores_exactly(make, attribute):
    env = walker()
    model = find_mujoco_model(env)
    values = getattr(model, attribute)
    original, subtree = values.copy(), model.body_subtreemass.copy()
    env.append_transform(make("sine", amplitude=0.5, period=8)).append_transform(
        ModelProbe(attribute)
    )
    for _ in range(2):  # every episode restarts at the unscaled model
        probed = sequence(env.rollout(20), attribute).numpy()
        for step, row in enumerate(probed):
            factor = 1 + 0.5 * math.sin(2 * math.pi * step / 8)
            np.testing.assert_array_equal(row, original * factor)
    env.close()
    np.testing.assert_array_equal(values, original)
    np.testing.assert_allclose(model.body_subtreemass, subtree, rtol=1e-12)


def test_mass_random_walk_moves_within_its_bounds_and_restarts_at_reset():
    env = walker()
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    env.append_transform(ScheduledMassScaling(std=0.05, bounds=[0.5, 1.5]))
    env.append_transform(ModelProbe("body_mass"))
    actions = random_actions(env, 100)
    masses = sequence(replay(env, 0, actions), "body_mass").numpy()
    ratios = masses[:, 1:] / original[1:]
    np.testing.assert_allclose(ratios, ratios[:, :1].repeat(ratios.shape[1], 1), rtol=1e-12)
    factors = ratios[:, 0]
    assert factors[0] == 1.0 and len(np.unique(factors)) > 50
    assert factors.min() >= 0.5 and factors.max() <= 1.5
    assert np.diff(factors).std() == pytest.approx(0.05, rel=0.3)
    assert model.body_subtreemass[0] == pytest.approx(model.body_mass.sum())  # kept up to date
    assert np.array_equal(env.reset()["body_mass"].numpy(), original)
    clean = replay(walker(), 0, actions)
    drifted = replay(env, 0, actions)
    assert torch.equal(drifted["observation"][0], clean["observation"][0])
    assert not torch.allclose(drifted["next", "observation"], clean["next", "observation"])
    env.close()
    assert np.array_equal(model.body_mass, original)


def test_scheduled_scaling_composes_with_a_fixed_one():
    env = walker()
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    env.append_transform(MassScaling(2.0))
    env.append_transform(ScheduledMassScaling("sine", amplitude=0.5, period=8))
    env.append_transform(ModelProbe("body_mass"))
    probed = sequence(env.rollout(10), "body_mass").numpy()
    for step, row in enumerate(probed):
        np.testing.assert_allclose(
            row, original * 2.0 * (1 + 0.5 * math.sin(math.pi * step / 4)), rtol=1e-12
        )
    env.close()
    np.testing.assert_allclose(model.body_mass, original, rtol=1e-12)


# ---------------------------------------------------------------------------- seeding and specs


SEEDED = {
    "obs_dropped": (
        lambda: DroppedObservations(0.3, 2, in_keys=["observation"], out_keys=["seen"]),
        lambda rollout: rollout["next", "seen"] != rollout["next", "observation"],
    ),
    "obs_stuck": (
        lambda: StuckObservations(0.3, 2, in_keys=["observation"], out_keys=["seen"]),
        lambda rollout: rollout["next", "seen"] != rollout["next", "observation"],
    ),
    "action_dropped": (
        lambda: DroppedActions(0.3, 2, executed_action_key="executed"),
        lambda rollout: rollout["next", "executed"] != rollout["action"],
    ),
    "action_stuck": (
        lambda: StuckActions(0.3, 2, executed_action_key="executed"),
        lambda rollout: rollout["next", "executed"] != rollout["action"],
    ),
    "action_repeated": (
        lambda: RepeatedActions(0.5, 1, executed_action_key="executed"),
        lambda rollout: rollout["next", "executed"] != rollout["action"],
    ),
    "mass_drift": (
        lambda: ScheduledMassScaling(std=0.05),
        lambda rollout: rollout["next", "body_mass"],
    ),
}


@pytest.mark.parametrize("name", list(SEEDED))
def test_same_seed_same_perturbation_different_seed_different(name):
    make, pattern = SEEDED[name]

    def build() -> TransformedEnv:
        return cartpole().append_transform(make()).append_transform(ModelProbe("body_mass"))

    env = build()
    actions = random_actions(env, 40)
    first = replay(env, 5, actions)
    assert pattern(first).any()
    assert (replay(env, 5, actions) == first).all()
    assert (replay(build(), 5, actions) == first).all()
    assert not torch.equal(pattern(replay(env, 6, actions)), pattern(first))


def test_two_corruptions_of_one_env_draw_different_numbers():
    env = cartpole()
    env.append_transform(DroppedObservations(0.5, in_keys=["observation"], out_keys=["a"]))
    env.append_transform(DroppedObservations(0.5, in_keys=["observation"], out_keys=["b"]))
    rollout = env.rollout(20)
    assert not torch.equal(rollout["next", "a"] == 0, rollout["next", "b"] == 0)


SPEC_CASES = {
    "obs_delay": lambda: ObservationDelay(3),
    "action_delay": lambda: ActionDelay(3),
    "obs_dropped": lambda: DroppedObservations(0.2, 2),
    "obs_stuck": lambda: StuckObservations(0.2, 2),
    "action_dropped": lambda: DroppedActions(0.2, 2),
    "action_stuck": lambda: StuckActions(0.2, 2),
    "action_repeated": lambda: RepeatedActions(0.5, 2),
    "mass_drift": lambda: ScheduledMassScaling(std=0.05),
    "friction_sine": lambda: ScheduledFrictionScaling("sine"),
}


@pytest.mark.parametrize("name", list(SPEC_CASES))
@pytest.mark.parametrize("family", list(FAMILIES))
def test_specs_are_unchanged(family, name):
    clean = FAMILIES[family]()
    env = FAMILIES[family]().append_transform(SPEC_CASES[name]())
    check_env_specs(env, seed=0)
    assert env.output_spec == clean.output_spec
    assert env.input_spec == clean.input_spec


def test_declared_spec_updates():
    env = cartpole().append_transform(ActionDelay(2, executed_action_key="executed_action"))
    env.append_transform(StuckObservations(0.1, in_keys=["observation"], out_keys=["stuck"]))
    check_env_specs(env, seed=0)
    assert isinstance(env.observation_spec["executed_action"], Unbounded)
    assert env.observation_spec["executed_action"].shape == env.action_spec.shape
    assert env.observation_spec["stuck"] == env.observation_spec["observation"]
    # A bounded entry whose box excludes 0 is widened to take the dropped values.
    bounded = Composite(
        x=Bounded(low=1.0, high=2.0, shape=(3,)), y=Bounded(low=-1.0, high=1.0, shape=(2,))
    )
    widened = DroppedObservations(0.1, in_keys=["x", "y"]).transform_observation_spec(
        bounded.clone()
    )
    assert widened["x"] == Bounded(low=0.0, high=2.0, shape=(3,))
    assert widened["y"] == bounded["y"]
    # Images are taken by default (a uint8 box holds 0).
    pixels = make_env(
        "dmc_pixels",
        "swingup",
        domain="cartpole",
        image_size=32,
        frame_stack=1,
        perturbation={"obs_delay": 1},
    )
    (delay,) = [
        transform for transform in pixels.transform if isinstance(transform, ObservationDelay)
    ]
    reset = pixels.reset()
    assert delay.in_keys == ["pixels"]
    assert torch.equal(pixels.rand_step(reset.clone())["next", "pixels"], reset["pixels"])


def test_reprs():
    assert repr(ObservationDelay(3)) == "ObservationDelay(steps=3, in_keys=[], out_keys=[])"
    assert repr(ActionDelay(2, executed_action_key="e")) == (
        "ActionDelay(steps=2, action_key='action', executed_action_key='e')"
    )
    assert repr(DroppedObservations(0.05, 5)) == (
        "DroppedObservations(probability=0.05, duration=5, in_keys=[], out_keys=[])"
    )
    assert repr(RepeatedActions(1.0, 2)) == (
        "RepeatedActions(probability=1, duration=2, action_key='action', executed_action_key=None)"
    )
    assert repr(ScheduledMassScaling(std=0.02)) == (
        "ScheduledMassScaling(schedule='random_walk', std=0.02, bounds=[0.25, 1.75], bodies='all')"
    )
    assert repr(
        ScheduledPhysicsScaling("geom_friction", "sine", period=50, elements=["floor"])
    ) == (
        "ScheduledPhysicsScaling(attribute='geom_friction', schedule='sine', amplitude=0.25, "
        "period=50, elements=['floor'])"
    )


@pytest.mark.parametrize(
    "module", [delays, corruption, scheduled_physics], ids=lambda m: m.__name__
)
def test_docstring_examples_run(module):
    assert doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0


# --------------------------------------------------------------------------------- bad arguments


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: ObservationDelay(-1), r"steps must be an integer >= 0, got -1"),
        (lambda: ActionDelay(2.5), r"steps must be an integer >= 0, got 2\.5"),
        (lambda: ActionDelay(True), r"steps must be an integer >= 0, got True"),
        (lambda: DroppedObservations(1.5), r"probability must be a number in \[0, 1\], got 1\.5"),
        (lambda: StuckActions(-0.1), r"probability must be a number in \[0, 1\], got -0\.1"),
        (lambda: RepeatedActions(float("nan")), r"probability must be .*, got nan"),
        (lambda: DroppedActions(0.1, duration=0), r"duration must be an integer >= 1, got 0"),
        (
            lambda: StuckObservations(0.1, duration=1.5),
            r"duration must be an integer >= 1, got 1\.5",
        ),
        (lambda: ObservationDelay(2, out_keys=["x"]), "out_keys needs explicit in_keys"),
        (
            lambda: ScheduledMassScaling("linear"),
            r"schedule must be one of \['random_walk', 'sine'\], got 'linear'",
        ),
        (
            lambda: ScheduledMassScaling(bounds=[0.0, 2.0]),
            r"0 < low <= 1 <= high.*got \[0\.0, 2\.0\]",
        ),
        (lambda: ScheduledMassScaling(bounds=[1.2, 2.0]), r"got \[1\.2, 2\.0\]"),
        (lambda: ScheduledMassScaling(bounds=0.5), r"bounds must be \[low, high\].*got 0\.5"),
        (lambda: ScheduledMassScaling(std=-0.1), r"std must be finite and >= 0, got -0\.1"),
        (
            lambda: ScheduledMassScaling("sine", amplitude=1.0),
            r"amplitude must be in \[0, 1\).*got 1\.0",
        ),
        (lambda: ScheduledMassScaling("sine", period=0), r"period must be finite and > 0.*got 0"),
        (
            lambda: ScheduledMassScaling(amplitude=0.3),
            r"\['amplitude'\] do not apply to schedule='random_walk', which takes "
            r"\['std', 'bounds'\]",
        ),
        (lambda: ScheduledPhysicsScaling("body_mas", "sine"), "not an array of mujoco.MjModel"),
        (lambda: apply_perturbations(cartpole(), obs_delay=-2), "got -2"),
        (lambda: apply_perturbations(cartpole(), action_dropped=2.0), r"\[0, 1\], got 2\.0"),
        (lambda: apply_perturbations(cartpole(), obs_stuck=0.1, obs_stuck_duration=0), "got 0"),
        (lambda: apply_perturbations(cartpole(), mass_drift={"schedule": "saw"}), "got 'saw'"),
    ],
)
def test_bad_arguments_are_refused_with_the_value_named(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_unknown_bodies_of_a_scheduled_scaling_are_refused():
    with pytest.raises(ValueError, match=r"Unknown bodies \['torsoo'\].*'torso'"):
        walker().append_transform(ScheduledMassScaling(bodies=["torsoo"]))


def test_scheduled_scale_cannot_be_assigned():
    transform = ScheduledMassScaling(std=0.01)
    assert transform.scale == 1.0
    with pytest.raises(AttributeError):
        transform.scale = 2.0


# ------------------------------------------------------------------- composition and the factory


# Perturbations that act at every step (drifting mass, dropped and delayed observations,
# repeated and stuck actions), strongly enough to tell two 20-step rollouts apart.
PER_STEP_PERTURBATIONS = {
    "mass_drift": 0.05,
    "obs_dropped": 0.3,
    "obs_delay": 2,
    "action_repeated": 1,
    "action_repeated_probability": 0.5,
    "action_stuck": 0.2,
    "executed_action_key": "executed_action",
}


def test_apply_perturbations_orders_the_rwrl_transforms_and_records_next_to_the_env():
    env = apply_perturbations(
        cartpole(),
        **PER_STEP_PERTURBATIONS,
        obs_noise_std=0.1,
        action_noise_std=0.1,
        mass_scale=[0.5, 1.5],
        distractor_dim=2,
        damping_drift={"schedule": "sine", "amplitude": 0.3},
        obs_dropped_duration=5,
        obs_stuck=0.05,
        action_dropped=0.05,
        action_delay=3,
    )
    transforms = list(env.transform)[2:]
    assert [type(t).__name__ for t in transforms] == [
        "MassScaling",
        "ScheduledMassScaling",
        "ScheduledDampingScaling",
        "ObservationNoise",
        "DroppedObservations",
        "StuckObservations",
        "ObservationDelay",
        "SpuriousDistractors",
        "RepeatedActions",
        "StuckActions",
        "DroppedActions",
        "ActionNoise",
        "ActionDelay",
    ]
    recorders = [type(t).__name__ for t in transforms if getattr(t, "executed_action_key", None)]
    assert recorders == ["RepeatedActions"]
    assert transforms[4].duration == 5 and transforms[5].duration == 1
    check_env_specs(env, seed=0)
    rollout = env.rollout(30)
    assert rollout["observation"].shape == (30, 7)
    assert not torch.equal(rollout["next", "executed_action"], rollout["action"])
    # A recorder on its own is still a noiseless ActionNoise, and a delay records itself.
    assert [
        type(t).__name__ for t in apply_perturbations(cartpole(), executed_action_key="e").transform
    ][2:] == ["ActionNoise"]
    delayed = apply_perturbations(cartpole(), action_delay=2, executed_action_key="e")
    assert [type(t).__name__ for t in delayed.transform][2:] == ["ActionDelay"]
    assert delayed.transform[-1].executed_action_key == "e"


def test_perturbations_of_a_batched_env_follow_the_torch_seed_not_set_seed():
    def build(torch_seed: int) -> TransformedEnv:
        with torch.random.fork_rng():
            torch.manual_seed(torch_seed)
            return apply_perturbations(
                SerialEnv(2, cartpole),
                obs_dropped=0.3,
                action_dropped=0.3,
                executed_action_key="executed_action",
            )

    def drops(rollout: TensorDictBase) -> torch.Tensor:
        return torch.cat(
            [
                (rollout["next", "observation"] == 0).flatten(),
                (rollout["next", "executed_action"] == 0).flatten(),
            ]
        )

    env, twin, reseeded, other = build(1), build(1), build(1), build(2)
    actions = random_actions(env, 20)
    first = replay(env, 0, actions)
    assert drops(first).any()
    # Built alike and seeded alike: the same perturbed observations and executed actions.
    assert (replay(twin, 0, actions) == first).all()
    # ``set_seed`` reaches the workers' simulators only: seeding again does not replay the
    # drops, and another seed draws the same ones for the first episode.
    assert not torch.equal(drops(replay(env, 0, actions)), drops(first))
    assert torch.equal(drops(replay(reseeded, 3, actions)), drops(first))
    assert not torch.equal(drops(replay(other, 0, actions)), drops(first))
    for built in (env, twin, reseeded, other):
        built.close()


def test_rwrl_transforms_compose_with_the_papers():
    env = cartpole()
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    env.append_transform(MassScaling(2.0))
    env.append_transform(ScheduledMassScaling(std=0.02))
    env.append_transform(ObservationNoise(0.05))
    env.append_transform(DroppedObservations(0.1))
    env.append_transform(ObservationDelay(2))
    env.append_transform(RepeatedActions(0.5))
    env.append_transform(ActionNoise(0.2))
    env.append_transform(ActionDelay(2, executed_action_key="executed_action"))
    check_env_specs(env, seed=0)
    replay(env, 0, random_actions(env, 50))
    env.close()
    np.testing.assert_allclose(model.body_mass, original, rtol=1e-12)


@pytest.mark.slow
def test_inside_parallel_env_workers():
    env = ParallelEnv(2, perturbed_cartpole)
    actions = random_actions(env, 20)
    try:
        check_env_specs(env, seed=0)
        rollout = replay(env, 7, actions)
    finally:
        env.close()
    assert rollout.shape == (2, 20)
    for key in ("executed_action", "observation", "body_mass"):
        assert not torch.equal(rollout[0]["next", key], rollout[1]["next", key])
    single = replay(perturbed_cartpole(), 7, actions[:, 0])
    for key in ("executed_action", "observation", "body_mass"):
        assert torch.equal(single["next", key], rollout[0]["next", key])


def perturbed_cartpole() -> TransformedEnv:
    env = apply_perturbations(cartpole(), **PER_STEP_PERTURBATIONS)
    return env.append_transform(ModelProbe("body_mass"))


# ----------------------------------------------------------------------------------------- sweeps


RWRL_TRANSFORMS = {
    "action_delay": (ActionDelay, {"steps": 9}),
    "obs_delay": (ObservationDelay, {"steps": 9}),
    "obs_dropped": (DroppedObservations, {"probability": 0.1, "duration": 10}),
    "action_dropped": (DroppedActions, {"probability": 0.1, "duration": 10}),
    "obs_stuck": (StuckObservations, {"probability": 0.1, "duration": 10}),
    "action_stuck": (StuckActions, {"probability": 0.1, "duration": 10}),
    "action_repeated": (RepeatedActions, {"probability": 1.0, "duration": 2}),
    "mass_drift": (ScheduledMassScaling, {"schedule": "random_walk", "std": 0.02}),
}


def test_rwrl_sweeps_hold_the_combined_challenge_levels():
    assert set(RWRL_SWEEPS) == set(RWRL_TRANSFORMS)
    assert RWRL_SWEEPS["action_delay"].levels == RWRL_SWEEPS["obs_delay"].levels == (0, 3, 6, 9)
    for name in ("obs_dropped", "action_dropped", "obs_stuck", "action_stuck"):
        sweep = RWRL_SWEEPS[name]
        assert sweep.levels == (0.0, 0.01, 0.05, 0.1) and sweep.perturbation(0.0) == {}
        durations = [sweep.perturbation(level)[f"{name}_duration"] for level in sweep.levels[1:]]
        assert durations == [1, 5, 10]
    assert RWRL_SWEEPS["obs_dropped"].perturbation(0.05, {"distractor_dim": 4}) == {
        "distractor_dim": 4,
        "obs_dropped": 0.05,
        "obs_dropped_duration": 5,
    }
    assert RWRL_SWEEPS["action_repeated"].levels == (0, 1, 2)
    assert RWRL_SWEEPS["action_repeated"].perturbation(2) == {"action_repeated": 2}
    assert RWRL_SWEEPS["mass_drift"].levels == (0.0, 0.005, 0.01, 0.02)
    assert RWRL_SWEEPS["obs_delay"].with_levels([4.0]).perturbation(4.0) == {"obs_delay": 4}
    assert RWRL_SWEEPS["obs_stuck"].with_levels([0.2]).perturbation(0.2) == {"obs_stuck": 0.2}
    for family in ENV_SUITES:
        for name, sweep in RWRL_SWEEPS.items():
            assert env_suite(family).sweep(name) is sweep


@pytest.mark.parametrize("name", list(RWRL_TRANSFORMS))
def test_each_rwrl_sweep_builds_its_perturbed_env(name):
    sweep = env_suite("dmc").sweep(name)
    make, expected = RWRL_TRANSFORMS[name]

    def build(level):
        return make_env(
            "dmc",
            "swingup",
            domain="cartpole",
            episode_length=12,
            perturbation=sweep.perturbation(level),
        )

    hard = build(sweep.levels[-1])
    found = [transform for transform in hard.transform if isinstance(transform, make)]
    assert len(found) == 1
    assert {key: getattr(found[0], key) for key in expected} == expected
    assert hard.rollout(20).shape == (12,)
    assert not any(isinstance(transform, make) for transform in build(sweep.reference).transform)


def test_robustness_sweep_runs_an_rwrl_sweep():
    def env_fn(perturbation):
        return make_env(
            "dmc", "swingup", domain="cartpole", episode_length=15, perturbation=perturbation
        )

    policy = lambda td: td.set("action", torch.full((*td.batch_size, 1), 0.7))  # noqa: E731
    rows = robustness_sweep(policy, env_fn, "action_delay", levels=[0, 9], episodes=2, max_steps=15)
    assert [(row["level"], row["episode"]) for row in rows] == [(0, 0), (0, 1), (9, 0), (9, 1)]
    assert rows[0]["return"] != rows[2]["return"]  # nine steps of no force change the return
    assert {row["perturbation"] for row in rows} == {"action_delay"}


@pytest.mark.slow
def test_evaluate_recipe_runs_an_rwrl_sweep(
    trained_run: Path,  # noqa: F811 (the fixture of test_evaluation.py)
    tmp_path: Path,
) -> None:
    _recipe(
        "evaluate.py",
        f"run={trained_run}",
        "sweep=obs_stuck",
        "episodes=2",
        "max_steps=20",
        f"out={tmp_path}",
        "metrics=false",
    )
    rows = _rows(tmp_path / "robustness_obs_stuck.csv")
    assert [float(row["level"]) for row in rows] == [
        level for level in RWRL_SWEEPS["obs_stuck"].levels for _ in range(2)
    ]
    assert {row["perturbation"] for row in rows} == {"obs_stuck"}
    assert (tmp_path / "robustness_obs_stuck.png").stat().st_size > 0
