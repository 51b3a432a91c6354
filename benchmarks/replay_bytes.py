"""Bytes per stored transition of a training run's replay: storing every collected entry (the
recipe before it left ``unread_policy_entries`` out), and storing what the loss reads.

Builds the recipe's env, networks, loss and replay for the config given by the overrides
(default: the evidence campaign's walker_stand MTC run), collects ``--frames`` frames with the
actor and prints each collected entry with its bytes per transition and whether it is stored.

    MUJOCO_GL=egl python benchmarks/replay_bytes.py
    MUJOCO_GL=egl python benchmarks/replay_bytes.py env=dmc/finger_spin algo=sac
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from torchrl_mtc.data import unread_policy_entries
from torchrl_mtc.recipes.mtc_sac_utils import (
    make_loss_module,
    make_network_spec,
    make_replay,
    make_task_env,
)
from torchrl_mtc.recipes.run_config import register_resolvers
from torchrl_mtc.training import make_collector

ROOT = Path(__file__).resolve().parents[1]

CAMPAIGN = ["env=dmc/walker_stand", "algo=mtc_fast_dual", "algo.trained_positions=8", "network=small"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help=f"Hydra overrides (default: {' '.join(CAMPAIGN)})")
    parser.add_argument("--frames", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_resolvers()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose("config", overrides=args.overrides or CAMPAIGN)

    env = make_task_env(cfg, cfg.seed, train=True)
    spec = make_network_spec(cfg, env)
    networks = spec.build(env.action_spec_unbatched)
    loss = make_loss_module(cfg, networks, env)
    unread = unread_policy_entries(networks.actor, loss)
    replay = make_replay(cfg, spec, torch.device("cpu"), unread)
    collector = make_collector(env, networks.actor, total_frames=args.frames, frames_per_batch=args.frames,
                               init_random_frames=0)
    collected = next(iter(collector)).reshape(-1)
    collector.shutdown()
    replay.extend(collected)
    stored = replay[:]

    def row_bytes(value: torch.Tensor) -> int:
        return value[0].numel() * value.element_size()

    print(f"{cfg.env.name} {cfg.algo.name}, {len(collected)} frames\n{'entry':<28}{'bytes':>7}  stored")
    collected_total = stored_total = 0
    for key, value in collected.items(True, True):
        kept = key in stored.keys(True, True)
        collected_total += row_bytes(value)
        stored_total += row_bytes(value) if kept else 0
        print(f"{str(key):<28}{row_bytes(value):>7}  {'yes' if kept else 'no'}")
    extra = [key for key in stored.keys(True, True) if key not in collected.keys(True, True)]
    extra_bytes = sum(row_bytes(stored.get(key)) for key in extra)
    print(f"{' + '.join(map(str, extra)) + ' (the buffer)':<28}{extra_bytes:>7}  yes")
    everything, lean = collected_total + extra_bytes, stored_total + extra_bytes
    print(f"bytes per stored transition: all collected entries {everything}, only those the loss "
          f"reads {lean} ({lean / everything:.2f})")


if __name__ == "__main__":
    main()
