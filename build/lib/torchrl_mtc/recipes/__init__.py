"""The recipes' pieces that read their Hydra config: what ``recipes/mtc_sac.py`` and
``recipes/evaluate.py`` accept (:mod:`~torchrl_mtc.recipes.run_config`), their run folder, console
log and stop signals, and the builders of what they train and evaluate from a config.

The floor above :mod:`torchrl_mtc.training`: it needs the ``recipes`` extra (Hydra, OmegaConf,
tqdm), which nothing below it imports. Recipe functions a launcher pickles (Hydra's submitit
jobs, ``ParallelEnv`` workers) are found here by import, with no path set up.
"""
