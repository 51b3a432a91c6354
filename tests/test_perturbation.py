"""The perturbation description: its settings, its table, and the keyword forms built on it."""

import dataclasses
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from torchrl_mtc.envs import (
    PERTURBATION_TABLE,
    Perturbation,
    apply_perturbations,
    make_dmc_env,
    perturbation_transforms,
)
from torchrl_mtc.envs.perturbation import PERTURBATION_SETTINGS

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "perturbation"

# A value that turns each row on, and the transform it adds, in the table's order.
ON = {
    "mass_scale": (2.0, "MassScaling"),
    "friction_scale": (1.5, "FrictionScaling"),
    "damping_scale": (0.5, "DampingScaling"),
    "mass_drift": (0.01, "ScheduledMassScaling"),
    "friction_drift": (0.01, "ScheduledFrictionScaling"),
    "damping_drift": ({"schedule": "sine", "amplitude": 0.3, "period": 10}, "ScheduledDampingScaling"),
    "obs_noise_std": (0.1, "ObservationNoise"),
    "obs_dropped": (0.1, "DroppedObservations"),
    "obs_stuck": (0.1, "StuckObservations"),
    "obs_delay": (2, "ObservationDelay"),
    "distractor_dim": (3, "SpuriousDistractors"),
    "action_repeated": (1, "RepeatedActions"),
    "action_stuck": (0.1, "StuckActions"),
    "action_dropped": (0.1, "DroppedActions"),
    "action_noise_std": (0.1, "ActionNoise"),
    "action_delay": (2, "ActionDelay"),
}


def names(transforms):
    return [type(t).__name__ for t in transforms]


def test_every_row_of_the_table_adds_its_transform():
    assert [row.setting for row in PERTURBATION_TABLE] == list(ON)
    for setting, (value, transform) in ON.items():
        assert names(Perturbation(**{setting: value}).transforms()) == [transform]
    assert names(Perturbation().transforms()) == []


def test_the_table_order_is_the_transform_order():
    everything = Perturbation(**{setting: value for setting, (value, _) in ON.items()})
    assert names(everything.transforms()) == [transform for _, transform in ON.values()]
    mix = {"action_delay": 3, "obs_noise_std": 0.1, "distractor_dim": 2, "mass_drift": 0.02}
    assert names(perturbation_transforms(**mix)) == [
        "ScheduledMassScaling",
        "ObservationNoise",
        "SpuriousDistractors",
        "ActionDelay",
    ]
    assert names(perturbation_transforms(action_dropped=0.1, obs_stuck=0.2, friction_scale=2.0)) == [
        "FrictionScaling",
        "StuckObservations",
        "DroppedActions",
    ]


def test_the_perturbation_is_frozen_and_the_keyword_forms_build_it():
    perturbation = Perturbation(obs_delay=3, mass_scale=[0.5, 1.5])
    with pytest.raises(dataclasses.FrozenInstanceError):
        perturbation.obs_delay = 4
    assert names(perturbation_transforms(perturbation)) == names(
        perturbation_transforms(obs_delay=3, mass_scale=[0.5, 1.5])
    )
    assert names(perturbation_transforms(perturbation, action_delay=2, mass_scale=None)) == [
        "ObservationDelay",
        "ActionDelay",
    ]
    env = apply_perturbations(make_dmc_env("cartpole", "swingup"), perturbation)
    assert names(env.transform)[-2:] == ["MassScaling", "ObservationDelay"]
    assert env.rollout(3).shape == (3,)


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"obs_noise_std": -0.1}, "obs_noise_std must be finite and >= 0, got -0.1."),
        ({"action_noise_std": [0.1, -1.0]}, "action_noise_std must be finite and >= 0"),
        ({"mass_scale": 0}, "scale must be finite and > 0, got 0."),
        ({"obs_dropped": 2.0}, "[0, 1], got 2.0"),
        ({"obs_stuck": 0.1, "obs_stuck_duration": 0}, "duration must be an integer >= 1, got 0."),
        ({"action_delay": -2}, "got -2"),
        ({"mass_drift": {"schedule": "saw"}}, "got 'saw'"),
    ],
)
def test_a_bad_value_is_refused_on_construction_as_by_the_transforms(settings, message):
    with pytest.raises(ValueError) as error:
        Perturbation(**settings)
    assert message in str(error.value)
    with pytest.raises(ValueError) as keyword_error:
        perturbation_transforms(**settings)
    assert str(keyword_error.value) == str(error.value)


def test_a_duration_only_matters_when_its_perturbation_is_on():
    assert Perturbation(obs_dropped_duration=0).transforms() == []


def test_from_a_config_mapping_and_back():
    for path in sorted(CONFIGS.glob("*.yaml")):
        config = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        assert set(config) <= set(PERTURBATION_SETTINGS)
        perturbation = Perturbation(**config)
        assert Perturbation(**perturbation.to_config()) == perturbation
    assert Perturbation(**{"mass_scale": [0.5, 1.5], "obs_noise_std": 0.0}).to_config() == {
        "mass_scale": [0.5, 1.5]
    }
    assert Perturbation().to_config() == {}
    assert PERTURBATION_SETTINGS[:4] == ("obs_noise_std", "action_noise_std", "mass_scale", "distractor_dim")


def test_the_executed_action_is_recorded_by_the_action_transform_closest_to_the_env():
    recorded = Perturbation(executed_action_key="executed").transforms()
    assert names(recorded) == ["ActionNoise"]
    assert recorded[0].executed_action_key == "executed"
    delayed = Perturbation(action_repeated=1, action_delay=2, executed_action_key="e").transforms()
    assert [t.executed_action_key for t in delayed] == ["e", None]


@pytest.mark.parametrize("value", [0.1, 0.0])
def test_a_positional_setting_is_refused_with_the_keyword_form(value):
    with pytest.raises(TypeError, match=r"give settings by keyword, e.g. apply_perturbations\(env, obs_noise_std=0.1\)"):
        perturbation_transforms(value)
