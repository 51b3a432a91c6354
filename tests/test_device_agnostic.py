"""The GPU path checked on a CPU: every network, batch and env output on the ``meta`` device.

A CUDA update must not read a value back to the host (a sync, and a failed CUDA-graph capture),
copy a host tensor to the device on every call, or mix a CPU tensor with a device one (an
error on CUDA). :class:`DeviceAudit` records each of these while the code runs on ``meta``,
which has shapes and dtypes but no data; where a value is needed it gives zeros, so that the
code runs on and every problem is listed, each with the line of this project's code that
caused it. The few that belong (an env's physics runs on the host) are allowed by the
qualified name of the function they happen in.

The tests are named after the fixes of issue 40 they check: 3, ``gpu_check.py``'s networks on
a device; 4, evaluation accumulators on the env's device; 5, no host sync or host copy in the
update (gamma read with ``float``, boolean indexing, TanhNormal's CPU bounds); 6,
``loss_stats`` in one copy.
"""

from __future__ import annotations

import importlib.util
import sys
import traceback
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves, tree_map
from torch.utils.weak import WeakTensorKeyDictionary
from torchrl.objectives import SoftUpdate

from tests._factories import slice_batch, small_loss, small_networks, with_real_steps
from torchrl_mtc.data import TRAJECTORY_KEY
from torchrl_mtc.envs import make_env
from torchrl_mtc.evaluation import run_episodes
from torchrl_mtc.training import UpdateStep, loss_stats, make_optimizers

ROOT = Path(__file__).resolve().parents[1]
PROJECT_FOLDERS = ("torchrl_mtc", "recipes", "benchmarks")
DEVICE = torch.device("meta")
aten = torch.ops.aten

SYNC = "host sync"
TO_HOST = "device-to-host copy"
TO_DEVICE = "host-to-device copy"
MIXED = "CPU tensor meets device tensor"
#: ops whose output shape depends on the data: on CUDA each waits for the device
DATA_DEPENDENT = {aten.nonzero.default, aten.masked_select.default, aten.unique_dim.default,
                  aten._unique2.default, aten.argwhere.default, aten.repeat_interleave.Tensor}


@dataclass(frozen=True)
class Event:
    kind: str
    op: str
    where: str  # the innermost line of this project's code (and of a library below it)
    asked_by: str  # qualified name of the innermost function outside torch
    within: tuple[str, ...]  # qualified names of every function on the stack

    def __str__(self) -> str:
        return f"{self.kind}: {self.op} at {self.where}"


def _origin(frames: list[traceback.FrameSummary]) -> str:
    """The innermost line of this project's code, and of any library below it but torch."""

    def line(frame: traceback.FrameSummary, path: Path) -> str:
        return f"{path}:{frame.lineno} ({frame.name})"

    where, via = "outside this project", ""
    for frame in reversed(frames):
        path = Path(frame.filename)
        if ROOT in path.parents and path.relative_to(ROOT).parts[0] in PROJECT_FOLDERS:
            where = line(frame, path.relative_to(ROOT))
            break
        if not via and "site-packages" in path.parts:
            package = path.parts[path.parts.index("site-packages") + 1 :]
            if package[0] != "torch":
                via = " via " + line(frame, Path(*package))
    return where + via


def _stack() -> list[tuple[str, str]]:
    """``(qualified name, file)`` of every frame, the innermost first, this module's left out."""
    frame, stack = sys._getframe(), []
    while frame is not None:
        if frame.f_code.co_filename != __file__:
            stack.append((getattr(frame.f_code, "co_qualname", frame.f_code.co_name), frame.f_code.co_filename))
        frame = frame.f_back
    return stack


def _outside_torch(filename: str) -> bool:
    return Path(torch.__file__).parent not in Path(filename).parents


def _on_device(value) -> bool:
    return isinstance(value, torch.Tensor) and value.device == DEVICE


def _on_host(value) -> bool:
    return isinstance(value, torch.Tensor) and value.device.type == "cpu"


class DeviceAudit(TorchDispatchMode):
    """Records host syncs, host-device copies and CPU tensors meeting ``meta`` ones.

    The ones that belong are allowed by ``(kind, qualified function name)``: ``allow_at`` when
    that function asked for it itself (the innermost function outside torch), ``allow_in`` when
    it is anywhere on the stack (an env's host-side step). Scalar CPU tensors meeting device
    ones are fine: CUDA takes them as kernel arguments.
    """

    def __init__(
        self,
        allow_at: dict[tuple[str, str], str] | None = None,
        allow_in: dict[tuple[str, str], str] | None = None,
    ) -> None:
        super().__init__()
        self.allow_at, self.allow_in = allow_at or {}, allow_in or {}
        self.events: list[Event] = []
        self._truth = WeakTensorKeyDictionary()

    def _record(self, kind: str, func) -> None:
        stack = _stack()
        asked_by = next((name for name, filename in stack if _outside_torch(filename)), "")
        within = tuple(name for name, _ in stack)
        if (kind, asked_by) in self.allow_at or any((kind, name) in self.allow_in for name in within):
            return
        self.events.append(Event(kind, str(func), _origin(traceback.extract_stack()), asked_by, within))

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        leaves = tree_leaves((args, kwargs))
        if not any(_on_device(leaf) for leaf in leaves) and kwargs.get("device") != DEVICE:
            return func(*args, **kwargs)
        if func is aten.is_set_to.default:  # no meta kernel; SoftUpdate asks it when built
            first, second = args
            return (first.untyped_storage()._cdata == second.untyped_storage()._cdata
                    and first.storage_offset() == second.storage_offset()
                    and first.shape == second.shape and first.stride() == second.stride())
        if func is aten._local_scalar_dense.default:
            self._record(SYNC, func)
            return self._truth.get(args[0], False if args[0].dtype == torch.bool else 0)
        if func in (aten.all.default, aten.any.default):
            # read as if every check held and no flag were set: all() true, any() false
            out = func(*args, **kwargs)
            self._truth[out] = func is aten.all.default
            return out
        if func is aten._to_copy.default:
            source, target = args[0], kwargs.get("device", args[0].device)
            if _on_device(source) and torch.device(target).type == "cpu":
                self._record(TO_HOST, func)
                return torch.zeros(source.shape, dtype=kwargs.get("dtype") or source.dtype)
            if _on_host(source) and torch.device(target) == DEVICE:
                self._record(TO_DEVICE, func)
            return func(*args, **kwargs)
        if func is aten.copy_.default:
            target, source = args[0], args[1]
            if _on_host(target) and _on_device(source):
                self._record(TO_HOST, func)
                return target
            if _on_device(target) and _on_host(source) and source.dim() > 0:
                self._record(TO_DEVICE, func)
            return func(target, source.to(DEVICE) if _on_host(source) else source, **kwargs)
        if any(_on_host(leaf) and leaf.dim() > 0 for leaf in leaves):
            self._record(MIXED, func)
            args, kwargs = tree_map(lambda v: v.to(DEVICE) if _on_host(v) else v, (args, kwargs))
        if func in DATA_DEPENDENT or _indexes_with_mask(func, args):
            self._record(SYNC, func)
            return _all_true_stand_in(func, args, kwargs)
        return func(*args, **kwargs)


def _indexes_with_mask(func, args) -> bool:
    if func not in (aten.index.Tensor, aten.index_put.default, aten.index_put_.default):
        return False
    return any(index is not None and index.dtype == torch.bool for index in args[1])


def _all_true_stand_in(func, args, kwargs):
    """The op as if every mask entry were true (``meta`` has no data to count them)."""
    if func is aten.nonzero.default:
        return torch.zeros(args[0].numel(), args[0].dim(), dtype=torch.long, device=DEVICE)
    if func in (aten.index.Tensor, aten.index_put.default, aten.index_put_.default):
        indices = []
        for index in args[1]:
            if index is not None and index.dtype == torch.bool:
                indices += [torch.zeros(index.numel(), dtype=torch.long, device=DEVICE)] * index.dim()
            else:
                indices.append(index)
        return func(args[0], indices, *args[2:], **kwargs)
    raise NotImplementedError(f"DeviceAudit has no stand-in for {func}")


def assert_no_events(events: list[Event], what: str) -> None:
    """Fails listing each distinct event once, with how often it happened."""
    if events:
        counts = Counter(map(str, events))
        lines = [f"  {count}x {event}" for event, count in counts.items()]
        pytest.fail(f"{what} on a device:\n" + "\n".join(lines), pytrace=False)


def meta_update(**loss_kwargs) -> UpdateStep:
    """The recipe's update of a small MTC loss, on ``meta``.

    Adam is torch's ``foreach`` one with its step count on the host: the fused and capturable
    kernels the recipe uses refuse ``meta``; the step count stays on the host either way.
    """
    loss = small_loss(**loss_kwargs).to(DEVICE)
    optimizers = make_optimizers(loss.parameter_groups(), 1e-3, fused=False)
    with DeviceAudit():  # building the target update is no part of the audit
        target_update = SoftUpdate(loss, tau=0.5)
    return UpdateStep(loss, optimizers, target_update, 1)


#: syncs that CUDA-graph capture (and torch.compile) skips
SKIPPED_IN_CAPTURE = {
    (SYNC, "TanhNormal.__init__"): "TorchRL checks the bounds unless the stream is capturing",
}
#: what an evaluation rollout on a device does on the host by design
ROLLOUT_ALLOW_AT = {
    **SKIPPED_IN_CAPTURE,
    (SYNC, "_run_round"): "done.all() ends the round early",
    (TO_HOST, "_run_round"): "the episodes' returns and lengths come back as numpy arrays",
}
ROLLOUT_ALLOW_IN = {
    (TO_HOST, "GymLikeEnv._step"): "the physics runs on the host: the action goes there",
    (TO_DEVICE, "GymLikeEnv._step"): "and the observation, reward and done come back",
    (TO_DEVICE, "GymLikeEnv._reset"): "the first observation comes back",
    (SYNC, "EnvBase._reset_check_done"): "TorchRL checks that a reset env is not done",
}


@pytest.fixture(scope="module")
def rollout_events() -> list[Event]:
    """The events of two evaluation episodes of finger_spin, the env and the actor on the device."""
    with DeviceAudit():  # building the env reads its specs and resets it: no part of the audit
        env = make_env("dmc", "spin", 0, domain="finger", device=DEVICE)
    actor = small_networks().to(DEVICE).actor
    audit = DeviceAudit(ROLLOUT_ALLOW_AT, ROLLOUT_ALLOW_IN)
    with audit:
        episodes = run_episodes(actor, env, episodes=2, max_steps=3)
    env.close()
    assert episodes.returns.shape == (2,)
    return audit.events


def test_fix4_an_evaluation_rollout_keeps_its_accumulators_on_the_env_device(rollout_events):
    own = [event for event in rollout_events if event.asked_by == "_run_round"]
    assert_no_events(own, "the evaluation rollout's own code")


def test_fix5_the_actor_acts_on_the_device_without_host_sync_or_host_copy(rollout_events):
    others = [event for event in rollout_events if event.asked_by != "_run_round"]
    assert_no_events(others, "the actor, in an evaluation rollout")


def test_fix5_a_masked_update_has_no_host_sync_or_host_copy():
    step = meta_update(trained_positions=2)
    # slices cut at an episode start: the loss trains only their real steps (boolean masks)
    batch = with_real_steps(slice_batch(steps=step.loss.slice_length), torch.arange(16) % 5 + 1)
    batch = batch.to(DEVICE)
    audit = DeviceAudit(SKIPPED_IN_CAPTURE)
    with audit:
        for _ in range(2):  # the second with the target networks moved
            out = step(batch)
    assert_no_events(audit.events, "an MTC update (forward, backward, Adam steps, target update)")
    assert all(out[key].device == DEVICE for key in step.loss_keys)


def test_fix6_loss_stats_reads_every_scalar_in_one_copy():
    step = meta_update()
    with DeviceAudit():
        out = step(slice_batch(steps=step.loss.slice_length).to(DEVICE))
    audit = DeviceAudit()
    with audit:
        stats = loss_stats(out)
    assert [event.kind for event in audit.events] == [TO_HOST], "\n".join(map(str, audit.events))
    assert set(stats) == {key for key, value in out.items() if value.numel() == 1}


def test_loss_stats_gives_the_values_item_gives():
    loss = small_loss()
    out = loss(slice_batch(steps=loss.slice_length)).detach()
    scalars = {key: value for key, value in out.items() if value.numel() == 1}
    assert len(scalars) > 10
    assert loss_stats(out) == {key: value.item() for key, value in scalars.items()}


def test_fix3_gpu_check_builds_its_update_on_the_device_it_is_given():
    spec = importlib.util.spec_from_file_location("gpu_check", ROOT / "benchmarks" / "gpu_check.py")
    gpu_check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gpu_check)
    with DeviceAudit():  # TorchRL reads the parameters when it builds the loss's targets
        step, batch = gpu_check.update_step("MTC K=1 fp32", 16, "eager", DEVICE)
    assert {param.device for param in step.loss.parameters()} == {DEVICE}
    assert batch.device == DEVICE
    # drawn by the recipe's slice sampler: some slices start at an episode start
    mask = batch.get(("collector", "mask"))
    assert mask.device == DEVICE and (TRAJECTORY_KEY in batch.keys(True))


@pytest.mark.parametrize("fixed_alpha", [False, True])
def test_the_dual_reads_the_losss_multiplier_after_a_move(fixed_alpha):
    """``.to(meta)`` gives parameters new objects; the dual, held outside the loss's module tree,
    must follow, or alpha stays behind on the CPU."""
    loss = small_loss(fixed_alpha=fixed_alpha, alpha_init=0.1).to(DEVICE)
    shared = loss.tc_alpha if fixed_alpha else loss.log_tc_alpha
    assert shared.device == DEVICE
    assert (loss.tc_dual.fixed_value if fixed_alpha else loss.tc_dual.log_alpha) is shared
    assert loss.alpha.device == DEVICE
