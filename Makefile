# `make test` and `make train` build .venv from this repository's files alone.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: venv test test-fast quickstart train lint clean

venv: $(STAMP)

$(STAMP): pyproject.toml requirements-dev.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -r requirements-dev.txt -e ".[envs,recipes,test]"
	touch $(STAMP)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m "not slow"

# MTC (algo=mtc, its regulariser in the loss) learning to balance InvertedPendulum-v5 in about
# 4 minutes of training on two cores, with the quick start's own settings, not the paper's:
# network=quickstart and optim=quickstart (configs/), history 4 and batches of 128 (README,
# "Quick start"): runs/<name>/{metrics.csv,learning_curve.png,policy.pt}
QUICKSTART := env=gym/InvertedPendulum-v5 network=quickstart optim=quickstart algo.history_length=4 \
	env.batch_size=128 collector.total_frames=8000 collector.init_random_frames=1000 \
	eval.interval_frames=2000 eval.episodes=5 checkpoint.interval_frames=4000 logger.interval_frames=500

quickstart: $(STAMP)
	$(VENV)/bin/python recipes/mtc_sac.py $(QUICKSTART) $(ARGS)

# the paper's settings; extra Hydra overrides in ARGS, e.g. make train ARGS="env=dmc/walker_walk"
train: $(STAMP)
	$(VENV)/bin/python recipes/mtc_sac.py $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV)
