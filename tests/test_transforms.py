"""Perturbation transforms on real MuJoCo envs: dm_control, gymnasium MuJoCo and Meta-World."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import functools  # noqa: E402
import pickle  # noqa: E402
from copy import deepcopy  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Unbounded  # noqa: E402
from torchrl.envs import (  # noqa: E402
    DMControlEnv,
    EnvBase,
    GymEnv,
    ParallelEnv,
    SerialEnv,
    Transform,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs  # noqa: E402

from tests._rollouts import random_actions  # noqa: E402
from tests._rollouts import replay as replay_actions  # noqa: E402
from torchrl_mtc.envs import (  # noqa: E402
    ActionNoise,
    ActuatorGearScaling,
    DampingScaling,
    FrictionScaling,
    MassScaling,
    ObservationNoise,
    PhysicsScaling,
    SpuriousDistractors,
    apply_perturbations,
    find_mujoco_model,
    make_dmc_env,
    make_gym_env,
    make_metaworld_env,
)
from torchrl_mtc.envs.physics_scaling import element_names  # noqa: E402

FINGER_MASSES = np.array([0.0, 0.83345196, 0.68678148, 2.45881985])


def finger() -> TransformedEnv:
    return make_dmc_env("finger", "spin", seed=0)


def cheetah() -> TransformedEnv:
    return make_dmc_env("cheetah", "run", seed=0)


def compiled_subtree_mass(model) -> np.ndarray:
    """``body_subtreemass`` as MuJoCo computes it from ``body_mass`` when it compiles a model."""
    import mujoco

    twin = deepcopy(model)
    twin.body_subtreemass[:] = 0.0
    mujoco.mj_setConst(twin, mujoco.MjData(twin))
    return twin.body_subtreemass


def assert_body_masses(model, expected) -> None:
    """The model's body masses are ``expected`` and its subtree masses are compiled from them."""
    np.testing.assert_allclose(model.body_mass, expected, rtol=1e-12)
    np.testing.assert_allclose(model.body_subtreemass, compiled_subtree_mass(model), rtol=1e-12)


FAMILIES = {
    "dmc": finger,
    "gym": lambda: make_gym_env("HalfCheetah-v5"),
    "metaworld": lambda: make_metaworld_env("door-lock-v3"),
}


def replay(env: EnvBase, seed: int, steps: int, action_seed: int = 0) -> TensorDictBase:
    """Seeds ``env`` and rolls it out with a fixed, seeded action sequence."""
    return replay_actions(env, seed, random_actions(env, steps, action_seed))


class BodyMassProbe(Transform):
    """Test probe: reports the simulator's body masses as an observation entry."""

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        masses = find_mujoco_model(self.container).body_mass.copy()
        return next_tensordict.set("body_mass", torch.from_numpy(masses))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        nbody = find_mujoco_model(self.container).nbody
        observation_spec["body_mass"] = Unbounded(shape=(nbody,), dtype=torch.float64)
        return observation_spec


def all_perturbations(
    env: TransformedEnv, mass_scale=(0.5, 1.5), executed_action_key=None
) -> TransformedEnv:
    return apply_perturbations(
        env,
        obs_noise_std=0.1,
        action_noise_std=0.3,
        mass_scale=list(mass_scale),
        distractor_dim=3,
        executed_action_key=executed_action_key,
    )


def finger_with_probed_mass(scale) -> TransformedEnv:
    env = finger()
    env.append_transform(MassScaling(scale))
    return env.append_transform(BodyMassProbe())


def perturbed_finger_with_probed_mass() -> TransformedEnv:
    env = all_perturbations(finger(), [0.25, 4.0], executed_action_key="executed_action")
    return env.append_transform(BodyMassProbe())


# --------------------------------------------------------------------------- observation noise


def test_observation_noise_has_the_requested_std():
    env = finger().append_transform(
        ObservationNoise(0.05, in_keys=["observation"], out_keys=["noisy_observation"])
    )
    rollout = replay(env, seed=0, steps=600)
    noise = torch.cat([rollout["noisy_observation"], rollout["next", "noisy_observation"]])
    noise = noise - torch.cat([rollout["observation"], rollout["next", "observation"]])
    assert noise.numel() >= 5000
    assert noise.std().item() == pytest.approx(0.05, rel=0.05)
    assert abs(noise.mean().item()) < 4 * 0.05 / noise.numel() ** 0.5


def test_observation_noise_per_dimension_std():
    std = [0.0, 0.1, 1.0]
    transform = ObservationNoise(std, in_keys=["observation"])
    transform._set_seed(0)
    noisy = transform(TensorDict(observation=torch.zeros(5000, 3), batch_size=[5000]))
    empirical = noisy["observation"].std(0)
    assert empirical[0].item() == 0.0
    assert empirical[1:].tolist() == pytest.approx(std[1:], rel=0.05)


def test_observation_noise_of_zero_is_the_identity():
    clean = replay(finger(), seed=3, steps=20)
    noiseless = replay(finger().append_transform(ObservationNoise(0.0)), seed=3, steps=20)
    assert (noiseless == clean).all()


def test_observation_noise_is_added_at_reset_and_keeps_clean_values_apart():
    env = finger().append_transform(
        ObservationNoise(0.1, in_keys=["observation"], out_keys=["noisy_observation"])
    )
    check_env_specs(env)
    rollout = replay(env, seed=1, steps=5)
    clean = replay(finger(), seed=1, steps=5)
    # The env's own randomness is untouched: the clean entry is the unperturbed env's.
    assert torch.equal(rollout["observation"], clean["observation"])
    assert not torch.equal(rollout["noisy_observation"][0], rollout["observation"][0])


def test_observation_noise_defaults_to_every_floating_entry():
    env = TransformedEnv(DMControlEnv("finger", "spin"), ObservationNoise(0.1))
    env.reset()
    assert sorted(env.transform.in_keys) == ["position", "touch", "velocity"]
    pixels = make_dmc_env("finger", "spin", from_pixels=True, image_size=32)
    pixels.append_transform(ObservationNoise(0.1))
    check_env_specs(pixels)
    assert pixels.transform[-1].in_keys == []  # uint8 pixels are left alone
    assert pixels.observation_spec["pixels"].shape == (3, 32, 32)


# --------------------------------------------------------------------------------- action noise


def test_action_noise_is_clipped_and_the_recorded_action_is_the_policys():
    env = finger().append_transform(ActionNoise(2.0, executed_action_key="executed_action"))
    check_env_specs(env)
    policy_action = torch.full((2,), 0.9)
    rollout = env.rollout(200, lambda td: td.set("action", policy_action.clone()))
    assert (rollout["action"] == 0.9).all()
    executed = rollout["next", "executed_action"]
    assert executed.min() == -1.0 and executed.max() == 1.0
    assert ((executed == 1.0) | (executed == -1.0)).float().mean() > 0.3
    assert not torch.equal(executed, rollout["action"])
    assert (rollout["executed_action"][0] == 0).all()  # nothing executed before the first step


def test_action_noise_has_the_requested_std_and_changes_the_trajectory():
    env = make_gym_env("HalfCheetah-v5").append_transform(
        ActionNoise(0.05, clip=False, executed_action_key="executed_action")
    )
    rollout = replay(env, seed=0, steps=1000)
    noise = rollout["next", "executed_action"] - rollout["action"]
    assert noise.numel() >= 5000
    assert noise.std().item() == pytest.approx(0.05, rel=0.05)
    clean = replay(make_gym_env("HalfCheetah-v5"), seed=0, steps=1000)
    assert torch.equal(clean["observation"][0], rollout["observation"][0])
    assert not torch.allclose(clean["next", "observation"], rollout["next", "observation"])


# ------------------------------------------------------------------------------ physics scaling


def test_mass_scaling_scales_by_exactly_the_factor_without_compounding_and_restores():
    env = finger().append_transform(MassScaling(1.5))
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    np.testing.assert_allclose(original, FINGER_MASSES, rtol=1e-7)
    for _ in range(3):
        env.reset()
        assert np.array_equal(model.body_mass, original * 1.5)
    assert model.body_subtreemass[0] == pytest.approx(model.body_mass.sum())
    env.transform[-1].scale = 2.0
    assert np.array_equal(model.body_mass, original)  # restored as soon as the scale changes
    env.reset()
    assert np.array_equal(model.body_mass, original * 2.0)
    env.close()
    assert np.array_equal(model.body_mass, original)
    assert model.body_subtreemass[0] == pytest.approx(original.sum())


def test_mass_scaling_does_not_compound_when_the_env_is_wrapped_again():
    env = finger().append_transform(MassScaling(1.5))
    model = find_mujoco_model(env)
    env.reset()
    rewrapped = TransformedEnv(env, ObservationNoise(0.0), auto_unwrap=True)  # clones them
    rewrapped.reset()
    np.testing.assert_allclose(model.body_mass, FINGER_MASSES * 1.5, rtol=1e-7)


@pytest.mark.parametrize("reset_between", [False, True], ids=["appended-together", "reset-between"])
def test_stacked_mass_scalings_multiply_and_close_back_to_the_original(reset_between):
    env = cheetah()
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    env.append_transform(MassScaling(2.0))
    if reset_between:
        env.reset()
    env.append_transform(MassScaling(3.0))
    for _ in range(3):
        env.reset()
        assert_body_masses(model, original * 6.0)
    env.close()
    assert_body_masses(model, original)


def test_a_per_body_scaling_multiplies_a_global_one():
    env = cheetah()
    model = find_mujoco_model(env)
    expected = model.body_mass * 2.0
    expected[model.body("torso").id] *= 1.5
    env.append_transform(MassScaling(2.0)).append_transform(MassScaling({"torso": 1.5}))
    env.reset()
    assert_body_masses(model, expected)


def test_changing_or_taking_out_one_stacked_scaling_keeps_the_others():
    env = cheetah()
    model = find_mujoco_model(env)
    original = model.body_mass.copy()
    first, second = MassScaling(2.0), MassScaling(3.0)
    env.append_transform(first).append_transform(second)
    env.reset()
    first.scale = 4.0
    np.testing.assert_allclose(model.body_mass, original * 3.0, rtol=1e-12)
    env.reset()
    np.testing.assert_allclose(model.body_mass, original * 12.0, rtol=1e-12)
    env.transform.pop(len(env.transform) - 2).close()
    np.testing.assert_allclose(model.body_mass, original * 3.0, rtol=1e-12)
    env.reset()
    assert_body_masses(model, original * 3.0)
    env.close()
    np.testing.assert_allclose(model.body_mass, original, rtol=1e-12)


def test_stacked_scalings_with_a_range_do_not_drift_over_resets():
    stacked = finger().append_transform(MassScaling([0.5, 1.5])).append_transform(MassScaling(2.0))
    single = finger().append_transform(MassScaling([0.5, 1.5]))
    stacked.set_seed(3)
    single.set_seed(3)
    for _ in range(100):
        stacked.reset()
        single.reset()
        np.testing.assert_allclose(
            find_mujoco_model(stacked).body_mass,
            find_mujoco_model(single).body_mass * 2.0,
            rtol=1e-12,
        )
    stacked.close()
    np.testing.assert_allclose(find_mujoco_model(stacked).body_mass, FINGER_MASSES, rtol=1e-7)


@pytest.mark.parametrize(
    ("make", "attribute"),
    [
        (FrictionScaling, "geom_friction"),
        (DampingScaling, "dof_damping"),  # finger_spin sets the hinge damping at every reset
        (ActuatorGearScaling, "actuator_gear"),
    ],
    ids=["friction", "damping", "gear"],
)
def test_stacked_scalings_of_other_arrays_multiply(make, attribute):
    env = finger()
    env.reset()
    values = getattr(find_mujoco_model(env), attribute)
    original = values.copy()
    env.append_transform(make(2.0))
    env.reset()
    env.append_transform(make(3.0))
    env.reset()
    np.testing.assert_allclose(values, original * 6.0, rtol=1e-12)
    env.close()
    np.testing.assert_allclose(values, original, rtol=1e-12)


def test_mass_scaling_changes_the_dynamics():
    clean = replay(finger(), seed=0, steps=50)
    unit = replay(finger().append_transform(MassScaling(1.0)), seed=0, steps=50)
    heavy = replay(finger().append_transform(MassScaling(1.5)), seed=0, steps=50)
    assert (unit == clean).all()
    assert torch.equal(heavy["observation"][0], clean["observation"][0])
    assert not torch.allclose(heavy["next", "observation"], clean["next", "observation"])


def test_mass_scaling_keeps_centre_of_mass_velocity_consistent():
    # cheetah_run rewards subtree_linvel; a stale body_subtreemass would scale it by the factor.
    import mujoco

    env = TransformedEnv(DMControlEnv("cheetah", "run"), MassScaling(2.0))
    env.reset()
    physics = env.base_env._env.physics
    physics.data.qvel[:] = 0.0
    physics.data.qvel[0] = 1.0  # root slides forward at 1 m/s
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    mujoco.mj_subtreeVel(physics.model.ptr, physics.data.ptr)
    assert physics.named.data.subtree_linvel["torso", "x"] == pytest.approx(1.0)


def test_mass_scaling_range_is_resampled_at_every_reset_and_seeded():
    env = finger_with_probed_mass([0.5, 1.5])

    def factors(seed: int, resets: int = 4) -> list[float]:
        env.set_seed(seed)
        masses = [env.reset()["body_mass"].numpy() for _ in range(resets)]
        ratios = [mass[1:] / FINGER_MASSES[1:] for mass in masses]
        for ratio in ratios:
            np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)  # one factor for all bodies
        return [float(ratio[0]) for ratio in ratios]

    first = factors(seed=0)
    assert all(0.5 <= factor <= 1.5 for factor in first)
    assert len(set(first)) == len(first)
    assert factors(seed=0) == first
    assert factors(seed=1) != first


def test_mass_scaling_per_body_mapping_from_hydra():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    config = OmegaConf.create(
        {"_target_": "torchrl_mtc.envs.MassScaling", "scale": {"spinner": 2.0, "distal": [0.5, 0.6]}}
    )
    env = finger().append_transform(instantiate(config))
    env.reset()
    proximal, distal, spinner = find_mujoco_model(env).body_mass[1:] / FINGER_MASSES[1:]
    assert spinner == pytest.approx(2.0)
    assert 0.5 <= distal <= 0.6
    assert proximal == pytest.approx(1.0)
    assert repr(env.transform[-1]) == "MassScaling(scale={'spinner': 2, 'distal': [0.5, 0.6]})"


@pytest.mark.parametrize(
    ("transform", "attribute", "row"),
    [
        (FrictionScaling(0.5, geoms=["cap1"]), "geom_friction", "cap1"),
        (DampingScaling(3.0, joints=["hinge"]), "dof_damping", "hinge"),
        (ActuatorGearScaling(0.8), "actuator_gear", None),
        (PhysicsScaling("body_inertia", 1.2, elements=["spinner"]), "body_inertia", "spinner"),
    ],
    ids=["friction", "damping", "gear", "inertia"],
)
def test_other_physics_scalings(transform, attribute, row):
    env = finger()
    original = getattr(find_mujoco_model(env), attribute).copy()
    env.append_transform(transform)
    env.reset()
    scaled = getattr(find_mujoco_model(env), attribute)
    factor = transform.scale
    if row is None:
        np.testing.assert_allclose(scaled, original * factor)
    else:
        names = element_names(find_mujoco_model(env), attribute)
        selected = np.array([name == row for name in names])
        np.testing.assert_allclose(scaled[selected], original[selected] * factor)
        np.testing.assert_array_equal(scaled[~selected], original[~selected])
    check_env_specs(env)


def test_scaling_inside_serial_env_workers_uses_each_workers_seed():
    env = SerialEnv(2, functools.partial(finger_with_probed_mass, [0.25, 4.0]))
    env.set_seed(7)
    masses = env.reset()["body_mass"].numpy()
    assert not np.allclose(masses[0], masses[1])
    single = finger_with_probed_mass([0.25, 4.0])
    single.set_seed(7)
    np.testing.assert_array_equal(single.reset()["body_mass"].numpy(), masses[0])


@pytest.mark.slow
def test_perturbations_inside_parallel_env_workers_use_each_workers_seed():
    env = ParallelEnv(2, perturbed_finger_with_probed_mass)
    try:
        check_env_specs(env)
        env.set_seed(7)
        first = env.reset()["body_mass"].numpy()
        ratios = first[:, 1:] / FINGER_MASSES[1:]
        assert not np.allclose(ratios[0], ratios[1])
        for ratio in ratios:
            np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)
            assert 0.25 <= ratio[0] <= 4.0
        second = env.reset()["body_mass"].numpy()
        assert not np.allclose(first, second)
        env.set_seed(7)
        np.testing.assert_array_equal(env.reset()["body_mass"].numpy(), first)
    finally:
        env.close()
    single = perturbed_finger_with_probed_mass()
    single.set_seed(7)
    np.testing.assert_array_equal(single.reset()["body_mass"].numpy(), first[0])


def test_noise_and_distractors_also_work_outside_a_batched_env():
    env = TransformedEnv(SerialEnv(2, finger))
    env.append_transform(ObservationNoise(0.1))
    env.append_transform(SpuriousDistractors(3))
    env.append_transform(ActionNoise(0.3, executed_action_key="executed_action"))
    check_env_specs(env)
    rollout = env.rollout(5)
    assert rollout["observation"].shape == (2, 5, 12)
    assert not torch.equal(rollout["observation"][0, :, 9:], rollout["observation"][1, :, 9:])
    assert not torch.equal(rollout["next", "executed_action"], rollout["action"])
    # A partial reset redraws the distractors of the reset env only.
    last = rollout[:, -1]["next"]
    partial = TensorDict(_reset=torch.tensor([[True], [False]]), batch_size=[2])
    reset = env.reset(partial.update(last.select("observation")))
    assert not torch.equal(reset["observation"][0, 9:], last["observation"][0, 9:])
    assert torch.equal(reset["observation"][1, 9:], last["observation"][1, 9:])


def test_a_bound_transform_pickles_without_its_model():
    env = finger().append_transform(MassScaling([0.5, 1.5]))
    env.reset()
    transform = env.transform[-1]
    assert transform._model is not None
    copy = pickle.loads(pickle.dumps(transform))
    assert copy._model is None and copy._factors is None
    assert repr(copy) == repr(transform)


# --------------------------------------------------------------------------------- distractors


def test_distractors_follow_a_stable_stationary_process():
    env = finger().append_transform(SpuriousDistractors(6, spectral_norm=0.9))
    transform = env.transform[-1]
    assert env.observation_spec["observation"].shape == (9 + 6,)
    assert torch.linalg.eigvals(transform.transition_matrix).abs().max() < 1
    rollout = replay(env, seed=0, steps=1000)
    distractors = torch.cat([rollout["observation"][:1], rollout["next", "observation"]])[:, 9:]
    tolerance = 5 / len(distractors) ** 0.5  # five standard errors of a covariance entry
    assert distractors.std(0).mean().item() == pytest.approx(1.0, abs=tolerance)
    transition = transform.transition_matrix
    residual = distractors[1:] - distractors[:-1] @ transition.T
    expected = torch.eye(6) - transition @ transition.T
    assert torch.allclose(torch.cov(residual.T), expected, atol=tolerance)
    # Correlated over time through A (E[x_{t+1} x_t^T] = A), yet not with actions or states.
    lag_one = distractors[1:].T @ distractors[:-1] / (len(distractors) - 1)
    assert torch.allclose(lag_one, transition, atol=tolerance)
    assert not torch.allclose(lag_one, transition.T, atol=tolerance)
    actions = rollout["action"]
    joint = torch.corrcoef(torch.cat([distractors[:-1], actions, rollout["observation"][:, :9]], 1).T)
    assert joint[:6, 6:].abs().max() < 0.2


def test_distractors_matrix_is_fixed_by_its_seed_and_the_state_by_the_env_seed():
    same = SpuriousDistractors(4, matrix_seed=3).transition_matrix
    assert torch.equal(same, SpuriousDistractors(4, matrix_seed=3).transition_matrix)
    assert not torch.equal(same, SpuriousDistractors(4, matrix_seed=4).transition_matrix)
    env = finger().append_transform(SpuriousDistractors(4, out_key="distractors"))
    check_env_specs(env)
    first = replay(env, seed=0, steps=10)
    assert first["distractors"].shape == (10, 4)
    assert first["observation"].shape == (10, 9)
    assert torch.equal(replay(env, seed=0, steps=10)["distractors"], first["distractors"])
    assert not torch.equal(replay(env, seed=1, steps=10)["distractors"], first["distractors"])
    assert not torch.equal(env.reset()["distractors"], first["distractors"][0])


# ------------------------------------------------------------------------------------- seeding


@pytest.mark.parametrize("family", ["dmc", "gym", "metaworld"])
def test_same_seed_same_perturbations_different_seed_different(family):
    def build() -> TransformedEnv:
        return all_perturbations(FAMILIES[family](), executed_action_key="executed_action")

    env = build()
    model = find_mujoco_model(env)
    first = replay(env, seed=5, steps=30)
    first_mass = model.body_mass.copy()
    again = replay(env, seed=5, steps=30)
    assert (again == first).all()
    assert np.array_equal(model.body_mass, first_mass)
    assert (replay(build(), seed=5, steps=30) == first).all()
    other = replay(env, seed=6, steps=30)
    assert not torch.equal(other["observation"], first["observation"])
    assert not torch.equal(other["next", "executed_action"], first["next", "executed_action"])
    assert not np.array_equal(model.body_mass, first_mass)


def test_two_noise_transforms_of_one_env_draw_different_numbers():
    env = finger().append_transform(
        ObservationNoise(0.1, in_keys=["observation"], out_keys=["a"])
    ).append_transform(ObservationNoise(0.1, in_keys=["observation"], out_keys=["b"]))
    td = env.reset()
    assert not torch.equal(td["a"], td["b"])


# ---------------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize("make", [ObservationNoise, ActionNoise], ids=["obs", "action"])
@pytest.mark.parametrize("std", [-0.1, [0.1, -0.2], float("nan"), []])
def test_bad_std_is_refused(make, std):
    with pytest.raises(ValueError, match="std"):
        make(std)


@pytest.mark.parametrize(
    ("scale", "message"),
    [
        (0.0, "> 0"),
        (-1.5, "-1.5"),
        (float("inf"), "scale must be finite and > 0, got inf"),
        (float("nan"), "scale must be finite and > 0, got nan"),
        ([1.5, 0.5], "empty or reversed"),
        ([1.0, 1.0], "empty or reversed"),
        ([], r"\[low, high\]"),
        ([0.0, 1.0], r"finite and > 0, got \[0.0, 1.0\]"),
        ([1.0, float("inf")], r"finite and > 0, got \[1.0, inf\]"),
        ({"spinner": -2.0}, "spinner"),
        ({"spinner": float("inf")}, "scale of 'spinner' must be finite and > 0, got inf"),
        ({"spinner": [0.5, float("nan")]}, "'spinner' range bounds must be finite and > 0"),
    ],
)
def test_bad_scale_is_refused(scale, message):
    with pytest.raises(ValueError, match=message):
        MassScaling(scale)


@pytest.mark.parametrize(
    ("domain", "task", "size"),
    [("finger", "spin", 9), ("manipulator", "bring_ball", 44)],  # manipulator's arm_pos: [8, 2]
)
def test_make_dmc_env_flattens_every_entry_in_dm_control_order(domain, task, size):
    env = make_dmc_env(domain, task, seed=0)
    spec = env.observation_spec["observation"]
    assert spec.shape == (size,) and spec.dtype == torch.float32
    check_env_specs(env)
    raw_env = DMControlEnv(domain, task)
    raw_env.set_seed(4)
    raw = raw_env.reset()
    expected = torch.cat([raw[key].flatten() for key in raw_env.observation_spec.keys()])
    env.set_seed(4)
    assert torch.equal(env.reset()["observation"], expected.float())


def test_unknown_names_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match=r"Unknown bodies \['spiner'\].*'spinner'"):
        finger().append_transform(MassScaling(1.5, bodies=["spiner"]))
    with pytest.raises(ValueError, match="'hinge'"):
        TransformedEnv(DMControlEnv("finger", "spin"), DampingScaling({"hing": 2.0}))
    with pytest.raises(ValueError, match="not an array of mujoco.MjModel"):
        PhysicsScaling("body_mas", 1.5)
    with pytest.raises(ValueError, match="finger/spin"):
        make_dmc_env("finger", "spn")
    with pytest.raises(ValueError, match="HalfCheetah-v5"):
        make_gym_env("HalfCheeta-v5")
    with pytest.raises(ValueError, match="door-lock-v3"):
        make_metaworld_env("door-lok-v3")


def test_envs_without_a_mujoco_model_are_refused():
    with pytest.raises(TypeError, match="not simulated by MuJoCo"):
        TransformedEnv(GymEnv("Pendulum-v1"), MassScaling(1.5))
    with pytest.raises(TypeError, match="inside\\s+each worker"):
        TransformedEnv(SerialEnv(2, finger), MassScaling(1.5))


def test_other_bad_arguments():
    with pytest.raises(ValueError, match="does not broadcast"):
        finger().append_transform(ObservationNoise([0.1, 0.2])).reset()
    with pytest.raises(ValueError, match="spectral_norm"):
        SpuriousDistractors(3, spectral_norm=1.0)
    with pytest.raises(ValueError, match="dim"):
        SpuriousDistractors(0)
    with pytest.raises(ValueError, match="out_keys needs explicit in_keys"):
        ObservationNoise(0.1, out_keys=["noisy"])


# --------------------------------------------------------------------------- specs and helpers



PERTURBATIONS = {
    "obs": lambda env: env.append_transform(ObservationNoise(0.05)),
    "action": lambda env: env.append_transform(ActionNoise(0.5, executed_action_key="executed")),
    "mass": lambda env: env.append_transform(MassScaling([0.5, 1.5])),
    "distractors": lambda env: env.append_transform(SpuriousDistractors(4)),
    "all": lambda env: all_perturbations(env, executed_action_key="executed"),
}


@pytest.mark.parametrize("family", list(FAMILIES))
@pytest.mark.parametrize("perturbation", list(PERTURBATIONS))
def test_check_env_specs(family, perturbation):
    env = PERTURBATIONS[perturbation](FAMILIES[family]())
    check_env_specs(env, seed=0)


def test_apply_perturbations_adds_only_what_is_asked_in_order():
    env = finger()
    assert apply_perturbations(env) is env
    assert len(env.transform) == 2
    all_perturbations(env, executed_action_key="executed")
    names = [type(transform).__name__ for transform in env.transform][2:]
    assert names == ["MassScaling", "ObservationNoise", "SpuriousDistractors", "ActionNoise"]
    with pytest.raises(ValueError, match="obs_noise_std"):
        apply_perturbations(finger(), obs_noise_std=-1.0)


def test_reprs():
    assert repr(ObservationNoise(0.1)) == "ObservationNoise(std=0.1, in_keys=[], out_keys=[])"
    assert (
        repr(ActionNoise([0.1, 0.2], clip=False))
        == "ActionNoise(std=[0.1, 0.2], clip=False, action_key='action', executed_action_key=None)"
    )
    assert repr(MassScaling([0.5, 1.5])) == "MassScaling(scale=[0.5, 1.5], bodies='all')"
    assert (
        repr(PhysicsScaling("geom_friction", 0.5, elements=["floor"]))
        == "PhysicsScaling(attribute='geom_friction', scale=0.5, elements=['floor'])"
    )
    assert repr(SpuriousDistractors(3, out_key="d")) == (
        "SpuriousDistractors(dim=3, out_key='d', spectral_norm=0.9, scale=1, matrix_seed=0)"
    )


def test_hydra_plain_values():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    transforms = instantiate(
        OmegaConf.create(
            [
                {"_target_": "torchrl_mtc.envs.ObservationNoise", "std": [0.1] * 9},
                {"_target_": "torchrl_mtc.envs.FrictionScaling", "scale": [0.5, 1.5]},
                {"_target_": "torchrl_mtc.envs.SpuriousDistractors", "dim": 2},
            ]
        )
    )
    env = finger()
    for transform in transforms:
        env.append_transform(transform)
    check_env_specs(env)
