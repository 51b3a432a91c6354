"""The run folder's durability: checkpoint and replay commits, the lock, damaged files."""

import errno
import multiprocessing
import os
import shutil
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from tests._factories import small_loss, small_networks
from torchrl_mtc.data import make_slice_replay_buffer
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.objectives import PRESETS
from torchrl_mtc.training import (
    RUN_COLUMNS,
    CheckpointManager,
    MetricsCSV,
    Progress,
    RunFolderInUseError,
    RunLock,
    UnreadableFileError,
    load_policy,
    make_optimizers,
    policy_payload,
    restore_checkpoint,
    safe_load,
    save_checkpoint,
    save_policy,
)


def _transitions(count: int, start: int = 0) -> TensorDict:
    return TensorDict(
        {"step": torch.arange(start, start + count), "collector": {"traj_ids": torch.zeros(count, dtype=torch.long)}},
        [count],
    )


class _Run:
    """A loss, its optimizers, a replay buffer and a metrics file in ``folder``."""

    def __init__(self, folder, keep_last=2):
        networks = small_networks()
        self.spec = NetworkSpec("observation", (9,), latent_dim=6, encoder_hidden=(32, 32),
                                actor_hidden=(32, 32), critic_hidden=(32, 32))
        self.actor = networks.actor
        self.loss = small_loss(networks)
        self.optimizers = make_optimizers(self.loss.parameter_groups(), 1e-3)
        self.replay = make_slice_replay_buffer(1000, 4, 2)
        self.checkpoints = CheckpointManager(folder / "checkpoints", keep_last)
        self.metrics = MetricsCSV(folder / "metrics.csv", (*RUN_COLUMNS, *PRESETS["mtc"].metric_columns(self.loss)))

    def save(self, progress):
        payload = policy_payload(self.spec, self.actor, self.actor.spec["action"])
        return save_checkpoint(self.checkpoints, progress, config="seed: 0\n", loss=self.loss,
                               optimizers=self.optimizers, replay=self.replay, policy=payload)

    def restore(self):
        return restore_checkpoint(self.checkpoints, loss=self.loss, optimizers=self.optimizers,
                                  replay=self.replay, metrics=self.metrics)


def _saved_run(folder, frames=(100, 200, 300)):
    run = _Run(folder)
    for value in frames:
        run.replay.extend(_transitions(100, start=value - 100))
        run.save(Progress(frames=value, updates=value // 2))
    return run


def test_a_metrics_file_grows_by_the_columns_it_lacks_and_keeps_those_it_has(tmp_path):
    path = tmp_path / "metrics.csv"
    old = MetricsCSV(path, ["frames", "loss", "kl"])
    for frames in (100, 200, 300):
        old.append({"frames": frames, "loss": frames / 100, "kl": 0.5})
    path.write_text(path.read_text() + "400,4.")  # torn by a kill

    resumed = MetricsCSV(path, ["frames", "loss", "bound"])
    resumed.truncate_after(200)
    resumed.append({"frames": 300, "loss": 3.5, "bound": 0.25})

    assert resumed.columns == ["frames", "loss", "kl", "bound"]
    assert path.read_text().splitlines() == ["frames,loss,kl,bound", "100,1.0,0.5,", "200,2.0,0.5,", "300,3.5,,0.25"]


def test_each_kept_checkpoint_keeps_its_replay_dump(tmp_path):
    _saved_run(tmp_path)
    directory = tmp_path / "checkpoints"
    assert sorted(p.name for p in directory.iterdir()) == [
        "checkpoint_000000000200.pt", "checkpoint_000000000300.pt",
        "replay_000000000200", "replay_000000000300",
    ]


def test_a_dump_orphaned_by_a_crash_does_not_block_the_resume(tmp_path):
    run = _saved_run(tmp_path)
    # Killed after renaming the dump of frame 400 into place, before its checkpoint: both the
    # dump and a half-written temporary dump of the next checkpoint are left behind.
    run.replay.dumps(tmp_path / "checkpoints" / "replay_000000000400")
    run.replay.dumps(tmp_path / "checkpoints" / ".replay_000000000500.tmp")
    resumed = _Run(tmp_path)
    progress = resumed.restore()
    assert progress.frames == 300 and len(resumed.replay) == 300
    assert not (tmp_path / "checkpoints" / "replay_000000000400").exists()
    resumed.replay.extend(_transitions(100, start=300))
    progress.frames = 400
    resumed.save(progress)  # the frame-400 dump is written again without error
    assert (tmp_path / "checkpoints" / "replay_000000000400").is_dir()


def test_a_damaged_latest_checkpoint_falls_back_to_the_previous_one(tmp_path):
    _saved_run(tmp_path)
    latest = tmp_path / "checkpoints" / "checkpoint_000000000300.pt"
    latest.write_bytes(latest.read_bytes()[:1000])
    resumed = _Run(tmp_path)
    with pytest.warns(UserWarning, match="checkpoint_000000000300.pt"):
        progress = resumed.restore()
    assert progress.frames == 200 and progress.updates == 100
    assert len(resumed.replay) == 200  # the older checkpoint's own dump, not an empty buffer


def test_a_missing_dump_warns_that_the_buffer_refills(tmp_path):
    _saved_run(tmp_path)
    shutil.rmtree(tmp_path / "checkpoints" / "replay_000000000300")
    resumed = _Run(tmp_path)
    with pytest.warns(UserWarning, match="refills"):
        progress = resumed.restore()
    assert progress.frames == 300 and len(resumed.replay) == 0


@pytest.mark.parametrize("content", [b"", b"not a torch file", b"PK\x03\x04junk"])
def test_junk_files_are_named_in_the_error(tmp_path, content):
    path = tmp_path / "policy.pt"
    path.write_bytes(content)
    with pytest.raises(UnreadableFileError, match="policy.pt"):
        load_policy(path)
    with pytest.raises(UnreadableFileError, match="policy.pt"):
        safe_load(path)


def test_a_file_that_would_run_code_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"payload": _Run}, path)  # a class: unpickling it needs arbitrary code
    with pytest.raises(UnreadableFileError, match="evil.pt"):
        safe_load(path)


def test_policy_file_round_trip(tmp_path):
    run = _Run(tmp_path)
    save_policy(tmp_path / "policy.pt", run.spec, run.actor, run.actor.spec["action"], {"seed": 3})
    actor, payload = load_policy(tmp_path / "policy.pt")
    assert NetworkSpec.from_dict(payload["networks"]) == run.spec and payload["metadata"] == {"seed": 3}
    observation = TensorDict({"observation": torch.randn(4, 9)}, [4])
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(actor(observation.clone())["action"], run.actor(observation.clone())["action"])


def _hold_lock(folder, ready, release):
    with RunLock(folder):
        ready.set()
        release.wait(30)


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path):
    context = multiprocessing.get_context("spawn")
    ready, release = context.Event(), context.Event()
    holder = context.Process(target=_hold_lock, args=(tmp_path, ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(RunFolderInUseError, match=f"PID {holder.pid}"):
            RunLock(tmp_path).acquire()
    finally:
        release.set()
        holder.join(30)
    RunLock(tmp_path).acquire().release()  # free again once the holder is gone


def test_the_lock_of_a_killed_process_is_taken_over(tmp_path):
    code = f"from torchrl_mtc.training import RunLock; import os; RunLock({str(tmp_path)!r}).acquire(); os._exit(0)"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert (tmp_path / ".lock").read_text().strip().isdigit()
    lock = RunLock(tmp_path).acquire()
    assert (tmp_path / ".lock").read_text() == str(os.getpid())
    lock.release()


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs (skipped where this process may not mount one)."""
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount_point)],
                            capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {result.stderr.decode().strip()}")
    yield mount_point
    subprocess.run(["umount", str(mount_point)], check=True)


def test_a_full_disk_fails_clearly_and_the_run_resumes_once_there_is_room(small_disk):
    run = _saved_run(small_disk, frames=(100,))
    filler = small_disk / "filler"
    filler.write_bytes(b"\0" * (shutil.disk_usage(small_disk).free - 20_000))
    run.replay.extend(_transitions(100, start=100))
    with pytest.raises(OSError, match="no space left in .*checkpoints.*MB are free") as error:
        run.save(Progress(frames=200, updates=100))
    assert error.value.errno == errno.ENOSPC
    assert not list((small_disk / "checkpoints").glob("checkpoint_000000000200*"))
    filler.unlink()
    resumed = _Run(small_disk)
    progress = resumed.restore()
    assert progress.frames == 100 and len(resumed.replay) == 100
    resumed.replay.extend(_transitions(100, start=100))
    progress.frames = 200
    resumed.save(progress)
    assert _Run(small_disk).restore().frames == 200


def _step_optimizers(run, seed):
    torch.manual_seed(seed)
    for optimizer in run.optimizers.values():
        for group in optimizer.param_groups:
            for param in group["params"]:
                param.grad = torch.randn_like(param)
        optimizer.step()


def test_a_checkpoint_of_unfused_adams_resumes_into_fused_ones(tmp_path):
    # Checkpoints written before the optimizers were fused hold stock Adam states per loss key.
    old = _Run(tmp_path)
    old.optimizers = make_optimizers(old.loss.parameter_groups(), 1e-3, fused=False)
    _step_optimizers(old, seed=0)
    old.replay.extend(_transitions(10))
    old.save(Progress(frames=10, updates=1))
    resumed = _Run(tmp_path)
    assert resumed.restore().updates == 1
    (tmp_path / "twin").mkdir()
    twin = _Run(tmp_path / "twin")
    twin.loss.load_state_dict(old.loss.state_dict())
    twin.optimizers = make_optimizers(twin.loss.parameter_groups(), 1e-3, fused=False)
    for key, optimizer in twin.optimizers.items():
        optimizer.load_state_dict(old.optimizers[key].state_dict())
    for key, optimizer in resumed.optimizers.items():
        assert optimizer.param_groups[0]["fused"] is True, key
        assert optimizer.param_groups[0]["lr"] == old.optimizers[key].param_groups[0]["lr"]
        first = next(iter(optimizer.state.values()))
        assert first["step"].item() == 1.0
    _step_optimizers(resumed, seed=1)
    _step_optimizers(twin, seed=1)
    for (name, value), twin_value in zip(
        resumed.loss.state_dict().items(), twin.loss.state_dict().values(), strict=True
    ):
        torch.testing.assert_close(value, twin_value, rtol=1e-5, atol=1e-6, msg=name)
