"""What a run of ``mtc_sac.py`` keeps in its folder: ``metrics.csv`` (and the logger's copy), the
checkpoints a resume continues from, ``policy.pt`` and ``learning_curve.png``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import NestedKey
from torchrl.data import ReplayBuffer, TensorSpec
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule

from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.objectives import preset
from torchrl_mtc.recipes.mtc_sac_utils import make_logger, metric_tag, policy_metadata
from torchrl_mtc.recipes.run_folder import RunFolder
from torchrl_mtc.training import (
    RUN_COLUMNS,
    CheckpointManager,
    MetricsCSV,
    Progress,
    plot_learning_curve,
    policy_payload,
    restore_checkpoint,
    save_checkpoint,
    save_policy,
)


class RunRecords:
    """The records of the run in ``folder`` that trains ``loss`` with ``optimizers`` on ``replay``.

    Checkpoints and ``policy.pt`` hold the ``actor`` of the networks ``spec`` describes, for the
    actions of ``action_spec`` and the observation entries ``observation_keys``. :meth:`restore`
    continues from the folder's last checkpoint (the config was checked against the folder's
    once, by :func:`~torchrl_mtc.recipes.run_folder.prepare_run`).
    """

    def __init__(
        self,
        cfg: DictConfig,
        folder: RunFolder,
        *,
        loss: LossModule,
        optimizers: Mapping[str, torch.optim.Optimizer],
        replay: ReplayBuffer,
        spec: NetworkSpec,
        actor: ProbabilisticActor,
        action_spec: TensorSpec,
        observation_keys: Sequence[NestedKey] | None,
    ) -> None:
        self.cfg, self.folder, self.path = cfg, folder, folder.path
        self.loss, self.optimizers, self.replay = loss, optimizers, replay
        self.policy = (spec, actor, action_spec, policy_metadata(cfg))
        self.observation_keys = observation_keys
        self.checkpoints = CheckpointManager(self.path / "checkpoints", cfg.checkpoint.keep_last)
        self.metrics = MetricsCSV(self.path / "metrics.csv", (*RUN_COLUMNS, *preset(cfg.algo.preset).metric_columns(loss)))
        self.logger = make_logger(cfg, self.path)
        # resolved once, as every checkpoint saves it
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        self.progress = Progress()

    def restore(self) -> Progress:
        """Loads the last checkpoint (if any) and appends this process's record to ``provenance.yaml``."""
        self.progress = restore_checkpoint(
            self.checkpoints, loss=self.loss, optimizers=self.optimizers, replay=self.replay, metrics=self.metrics
        )
        self.folder.record_start(self.cfg, self.progress.frames)
        return self.progress

    def log(self, row: Mapping[str, float]) -> None:
        """Appends ``row`` to ``metrics.csv`` and gives it to the logger, each value in its tag group."""
        self.metrics.append(row)
        if self.logger is not None:
            for key, value in row.items():
                if key != "frames":  # the step of every value
                    self.logger.log_scalar(metric_tag(key), value, step=self.progress.frames)

    def checkpoint(self) -> None:
        save_checkpoint(
            self.checkpoints,
            self.progress,
            config=self.config_yaml,
            loss=self.loss,
            optimizers=self.optimizers,
            replay=self.replay if self.cfg.checkpoint.save_replay else None,
            policy=policy_payload(*self.policy, observation_keys=self.observation_keys),
        )

    def stop(self) -> str:
        """Checkpoints the frames trained since the last checkpoint, releases the folder and says
        how to resume."""
        if self.checkpoints.latest_frames() < self.progress.frames:
            self.checkpoint()
        self.folder.lock.release()
        return self.resume_line()

    def resume_line(self, *, interrupted_again: bool = False) -> str:
        """What an interrupted run says: the frame it stopped at and how to resume it (and, when
        a second signal cut the checkpoint short, the frame the resume continues from)."""
        line = (
            f"interrupted at frame {self.progress.frames}; resume with: python recipes/mtc_sac.py "
            f"resume={self.path}"
        )
        resumed_from = self.checkpoints.latest_frames()
        if interrupted_again and resumed_from < self.progress.frames:
            line += f" (it continues from frame {resumed_from}, the last checkpoint)"
        return line

    def finish(self) -> None:
        """Writes ``policy.pt`` and ``learning_curve.png`` and releases the run folder."""
        save_policy(self.path / "policy.pt", *self.policy, observation_keys=self.observation_keys)
        plot_learning_curve(
            self.path / "metrics.csv",
            self.path / "learning_curve.png",
            title=self.cfg.run_name,
            target_bound=self.cfg.algo.target_bound if preset(self.cfg.algo.preset).regularised else None,
        )
        self.folder.lock.release()
