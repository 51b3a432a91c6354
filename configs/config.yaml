# python recipes/mtc_sac.py [group=option ...] [key=value ...]
# network and optim come before algo: an algo may replace their options (algo/rpc_orig.yaml's
# `override`), and Hydra overrides only groups listed before the config that overrides them
defaults:
  - env: dmc/finger_spin
  - network: paper
  - optim: default
  - algo: mtc
  - collector: default
  - replay: default
  - eval: default
  - checkpoint: default
  - logger: csv
  - perturbation: none
  # the recipe keeps its console in the run folder's mtc_sac.log itself (torchrl_mtc/recipes/run_log.py)
  - override hydra/job_logging: none
  - _self_

seed: 0
# auto: cuda when available, else cpu
device: auto
# fp32, bf16 or auto. bf16: network forwards under bfloat16 autocast, densities, the bound,
# targets, reductions and optimizer state in fp32; it pays on CUDA and on CPUs with AMX or
# AVX512-BF16 and is emulated (2.6x to 3.8x slower than fp32, measured) on other CPUs, where the
# history LSTMs run in fp32 if oneDNN has no bf16 LSTM (no AVX512). auto: bf16 where it pays, else
# fp32; the run's config.yaml and provenance.yaml record the choice
precision: fp32
# torch.compile the whole update (loss, backward, optimizer steps); the LSTMs become traceable ones
compile: false
# torch.compile mode: null (default), reduce-overhead, max-autotune, ...
compile_mode: null
# capture the update in a CUDA graph (CUDA only; tensordict's CudaGraphModule)
cudagraphs: false
# torch intra-op threads (null: torch's default, one per core). 1, the default, never collapses
# when other processes share the cores (two spinning threads per process on two busy cores
# measured ~8x slower); on a dedicated many-core machine more threads speed up large CPU networks
threads: 1
# after this many updates the recipe says once how long the whole run takes at their rate
time_estimate_updates: 300
# a run folder to continue from its last checkpoint
resume: null
run_name: ${env.name}_${algo.name}_seed${seed}

hydra:
  # the recipe writes config.yaml and overrides.yaml into the run folder itself
  output_subdir: null
  run:
    dir: ${run_dir:${resume},runs/${run_name}_${now:%Y%m%d-%H%M%S}}
  sweep:
    dir: multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${run_name}
  job:
    chdir: false
