"""A policy trained anywhere, evaluated: ``evaluate_policy`` and ``evaluate.py policy=`` on a plain
TorchRL actor, the observation order checked, and policy files that refuse another network."""

from __future__ import annotations

import functools
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.test_evaluation import ENV, RECIPES, _rows
from torchrl_mtc.envs import PAPER_SWEEPS, RWRL_SWEEPS, concatenated_observation_keys, make_env
from torchrl_mtc.evaluation import check_observation, evaluate_policy
from torchrl_mtc.metrics import plot_robustness_curves
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.recipes.evaluate_utils import load_policy_to_evaluate, load_run
from torchrl_mtc.training import load_policy, policy_payload, save_policy
from torchrl_mtc.training.checkpoint import atomic_torch_save

FINGER_ENTRIES = ["position", "velocity", "touch"]  # dm_control's order; CatTensors sorts them
# a user's script: a plain TorchRL SAC actor (TorchRL's MLP, Tanh by default), fixed random weights
USER_MODULE = '''
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from torchrl_mtc.envs import make_env


def make_policy(env):
    torch.manual_seed(7)
    action_dim = env.action_spec.shape[-1]
    net = nn.Sequential(MLP(in_features=24, out_features=2 * action_dim, num_cells=[32, 32]), NormalParamExtractor())
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=env.action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": env.action_spec.space.low, "high": env.action_spec.space.high},
    )


def make_env_fn(perturbation):
    return make_env("dmc", "stand", domain="walker", episode_length=20, perturbation=perturbation)
'''
FAST = {"episodes": 2, "max_steps": 20, "trajectories": 2, "trajectory_steps": 20, "predictor_epochs": 2}
LABELS = {"task": "walker_stand", "method": "user_sac", "seed": 0}


def _evaluate_cli(cwd: Path, *arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(RECIPES / "evaluate.py"), *arguments],
        cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300,
    )


@pytest.fixture
def user_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    (tmp_path / "user_sac.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    import user_sac

    yield user_sac
    sys.modules.pop("user_sac", None)


def test_a_plain_torchrl_actor_evaluates_alike_from_python_and_the_command_line(tmp_path, user_module):
    env_fn = user_module.make_env_fn
    policy = user_module.make_policy(env_fn({}))
    assert isinstance(policy, TensorDictModuleBase)
    files = evaluate_policy(
        policy, env_fn, tmp_path / "python", [PAPER_SWEEPS["mass"].with_levels([0.5, 1.0])], labels=LABELS,
        **FAST, horizons=(3,)
    )
    names = ["robustness_mass.csv", "robustness_mass.png", "compressibility.csv", "predictability.csv",
             "trajectory.csv", "trajectories.png"]
    assert [path.name for path in files] == names

    result = _evaluate_cli(
        tmp_path, "policy=user_sac:make_policy", "env=dmc/walker_stand", "sweep=mass", "levels=[0.5,1.0]",
        *(f"{key}={value}" for key, value in FAST.items()), "horizons=[3]", f"out={tmp_path / 'cli'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for name in names:
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "python" / name).read_bytes(), name

    # the returns are those of a plain TorchRL rollout of the same batched env
    env = SerialEnv(2, functools.partial(env_fn, {"mass_scale": 0.5}))
    env.set_seed(0)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(20, policy, break_when_any_done=False)
    env.close()
    expected = rollout["next", "reward"].double().sum(dim=(1, 2)).tolist()
    measured = [float(row["return"]) for row in _rows(tmp_path / "python" / "robustness_mass.csv") if row["level"] == "0.5"]
    assert measured == pytest.approx(expected, rel=1e-12)
    assert measured[0] != measured[1]


def test_the_command_line_names_what_a_foreign_policy_lacks(tmp_path, user_module):
    with initialize_config_dir(str(RECIPES.parent / "configs"), version_base="1.3"):
        for arguments, message in [
            (["policy=user_sac:make_policy"], "policy= needs the env to evaluate it in: env=<family>/<task>"),
            (["policy=user_sac:no_such", "env=dmc/walker_stand"], "policy='user_sac:no_such': 'user_sac' has no function 'no_such'"),
            (["policy=user_sac", "env=dmc/walker_stand"], "policy='user_sac' is not module:function"),
            (["policy=no_module:f", "env=dmc/walker_stand"], "policy='no_module:f': cannot import 'no_module'"),
            (["policy=user_sac:make_policy", "env_fn=user_sac:make_env_fn"], "env_fn= needs max_steps="),
            ([], "give run=<run folder or policy file>, or policy=<module:function>"),
            ([f"run={tmp_path}", "env=dmc/walker_stand"], "env= and env_fn= go with policy="),
        ]:
            with pytest.raises(ValueError, match=re.escape(message)):
                load_policy_to_evaluate(compose("evaluate", overrides=arguments))
    result = _evaluate_cli(tmp_path, "policy=user_sac:make_policy", "env=dmc/walker_stand")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "out=null: policy= has no run folder to write into; give out=<folder>."
    ]


def test_env_fn_from_the_command_line(tmp_path, user_module):
    result = _evaluate_cli(
        tmp_path, "policy=user_sac:make_policy", "env_fn=user_sac:make_env_fn", "sweep=obs_noise",
        "levels=[0.1]", "metrics=false", "episodes=2", "max_steps=20", f"out={tmp_path}", "labels.method=mine",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rows = _rows(tmp_path / "robustness_obs_noise.csv")
    assert [(row["task"], row["method"], row["seed"], row["level"]) for row in rows] == [("make_env_fn", "mine", "0", "0.1")] * 2


def _finger_policy_file(path: Path, **save: object) -> Path:
    env = make_env("dmc", "spin", domain="finger")
    spec = NetworkSpec("observation", (9,), actor_hidden=(16,), architecture="sac",
                       dynamics_predictor=False, action_predictor=False)
    actor = spec.build_actor(env.action_spec)
    env_config = {"name": "finger_spin", "family": "dmc", "domain": "finger", "task": "spin",
                  "episode_length": 20, "options": {}}
    metadata = {"task": "finger_spin", "algo": "sac", "seed": 0, "env": env_config}
    return save_policy(path, spec, actor, env.action_spec, metadata,
                       observation_keys=concatenated_observation_keys(env), **save)


def test_an_env_of_permuted_observation_keys_is_refused(tmp_path):
    path = _finger_policy_file(tmp_path / "policy.pt")
    actor, payload = load_policy(path)
    assert payload["observation_keys"] == FINGER_ENTRIES
    sorted_env = functools.partial(make_env, "dmc", "spin", domain="finger", observation_keys=sorted(FINGER_ENTRIES))
    message = (
        r"^the policy reads 'observation' concatenated from \['position', 'velocity', 'touch'\], but the env "
        r"concatenates \['position', 'touch', 'velocity'\]: the same state in another order; build the env "
        r"with make_env\(\.\.\., observation_keys=\['position', 'velocity', 'touch'\]\)\.$"
    )
    with pytest.raises(ValueError, match=message):
        evaluate_policy(actor, lambda p: sorted_env(perturbation=p), tmp_path / "out", ["mass"], labels=LABELS,
                        observation_keys=payload["observation_keys"], **FAST)
    assert not list((tmp_path / "out").glob("*.csv"))  # refused before any episode
    check_observation(sorted_env(), "observation", [9], sorted(FINGER_ENTRIES))  # the right order passes

    result = _evaluate_cli(tmp_path, f"run={path}", "observation_keys=[position,touch,velocity]", "sweep=mass",
                           "levels=[1.0]", "metrics=false", "episodes=1", f"out={tmp_path / 'cli'}")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"the policy of {tmp_path} (trained on finger_spin) reads 'observation' concatenated from "
        "['position', 'velocity', 'touch'], but dmc task finger_spin concatenates ['position', 'touch', "
        "'velocity']: the same state in another order; build the env with make_env(..., "
        "observation_keys=['position', 'velocity', 'touch'])."
    ]
    # without observation_keys= the recipe builds the env in the order the file records
    result = _evaluate_cli(tmp_path, f"run={path}", "sweep=mass", "levels=[1.0]", "metrics=false", "episodes=1",
                           f"out={tmp_path / 'cli'}")
    assert result.returncode == 0, result.stderr[-2000:]


def _with_tanh(module: nn.Module) -> nn.Module:
    """``module`` with every ReLU replaced by a Tanh: the same weights' keys and shapes."""
    for parent in list(module.modules()):
        for name, child in parent.named_children():
            if isinstance(child, nn.ReLU):
                setattr(parent, name, nn.Tanh())
    return module


def test_a_policy_file_of_another_activation_is_refused(tmp_path):
    env = make_env("dmc", "spin", domain="finger")
    spec = NetworkSpec("observation", (9,), actor_hidden=(16,), architecture="sac",
                       dynamics_predictor=False, action_predictor=False)
    tanh_actor = _with_tanh(spec.build_actor(env.action_spec))
    assert tanh_actor.state_dict().keys() == spec.build_actor(env.action_spec).state_dict().keys()
    message = r"holds another network than its NetworkSpec builds: module '.*' is Tanh in the file, but the rebuilt actor has '.*' ReLU\.$"

    with pytest.raises(ValueError, match=message):
        save_policy(tmp_path / "saved.pt", spec, tanh_actor, env.action_spec, {"seed": 0})
    assert not (tmp_path / "saved.pt").exists()
    atomic_torch_save(policy_payload(spec, tanh_actor, env.action_spec, {"seed": 0}), tmp_path / "written.pt")
    with pytest.raises(ValueError, match=f"^{tmp_path / 'written.pt'} {message}"):
        load_policy(tmp_path / "written.pt")


def test_a_policy_file_names_what_it_lacks(tmp_path):
    path = _finger_policy_file(tmp_path / "policy.pt")
    _, payload = load_policy(path)
    for key, message in [
        ("action_low", r"lacks \['action_low'\]; a torchrl-mtc policy holds \['format', 'version'"),
        ("state_dict", r"lacks \['state_dict'\]"),
    ]:
        broken = {k: v for k, v in payload.items() if k != key}
        atomic_torch_save(broken, tmp_path / "broken.pt")
        with pytest.raises(ValueError, match=message):
            load_policy(tmp_path / "broken.pt")
    del payload["state_dict"]["module.0.module.0.0.weight"]
    atomic_torch_save(payload, tmp_path / "broken.pt")
    with pytest.raises(ValueError, match=r"holds no weight 'module\.0\.module\.0\.0\.weight'"):
        load_policy(tmp_path / "broken.pt")

    _, payload = load_policy(path)
    payload["metadata"] = {"seed": 0}
    atomic_torch_save(payload, tmp_path / "no_task.pt")
    result = _evaluate_cli(tmp_path, f"run={tmp_path / 'no_task.pt'}", "sweep=mass", "levels=[1.0]", "episodes=1")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"the metadata of {tmp_path / 'no_task.pt'} lacks 'task'; give save_policy metadata with "
        "['task', 'algo', 'seed', 'env'] (see torchrl_mtc.training.policy_file.METADATA_KEYS)."
    ]
    payload["metadata"] = {"task": "finger_spin", "algo": "sac", "seed": 0, "env": {"family": "dmc", "task": "spin"}}
    atomic_torch_save(payload, tmp_path / "no_env_name.pt")
    with pytest.raises(ValueError, match=r"the metadata 'env' of .*no_env_name\.pt lacks \['name', 'episode_length'\]"):
        load_run(str(tmp_path / "no_env_name.pt"))


def test_make_env_orders_the_observation_as_asked():
    default = make_env("dmc", "spin", domain="finger")
    reordered = make_env("dmc", "spin", domain="finger", observation_keys=["touch", "position", "velocity"])
    assert concatenated_observation_keys(default) == tuple(FINGER_ENTRIES)
    default.set_seed(3)
    reordered.set_seed(3)
    first, second = default.reset()["observation"], reordered.reset()["observation"]
    assert torch.equal(second, torch.cat([first[7:], first[:7]]))  # position (4) and velocity (3) after touch (2)
    with pytest.raises(ValueError, match=r"observation_keys=\['touch'\] is not an order of the entries of finger spin"):
        make_env("dmc", "spin", domain="finger", observation_keys=["touch"])
    with pytest.raises(ValueError, match="family='gym' observes 'observation' as it comes"):
        make_env("gym", "HalfCheetah-v5", observation_keys=["a"])


def test_robustness_figures_label_the_axis_from_the_sweep(tmp_path):
    sweep = RWRL_SWEEPS["action_delay"]
    scores = {"mtc": [[1.0, 0.8, 0.5], [0.9, 0.7, 0.6]]}
    levels = list(sweep.levels[:3])
    labelled = plot_robustness_curves(levels, scores, tmp_path / "sweep.png", sweep=sweep).read_bytes()
    explicit = plot_robustness_curves(levels, scores, tmp_path / "explicit.png", xlabel=sweep.label).read_bytes()
    generic = plot_robustness_curves(levels, scores, tmp_path / "generic.png").read_bytes()
    assert labelled == explicit != generic


DOCS = Path(__file__).resolve().parents[1] / "docs" / "evaluation.md"


def test_the_evaluation_docs_foreign_policy_example_runs(tmp_path, monkeypatch):
    section = DOCS.read_text().split("## Evaluating a policy trained elsewhere", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(textwrap.dedent(code), str(DOCS), "exec"), namespace)  # noqa: S102
    assert (tmp_path / "eval" / "robustness_obs_noise.csv").exists()
