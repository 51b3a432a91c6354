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

# a short finger_spin run on the CPU-sized networks: runs/<name>/{metrics.csv,learning_curve.png,policy.pt}
QUICKSTART := network=small collector.total_frames=6000 collector.init_random_frames=2000 \
	eval.interval_frames=2000 eval.episodes=3 checkpoint.interval_frames=2000 logger.interval_frames=1000

quickstart: $(STAMP)
	$(VENV)/bin/python recipes/mtc_sac.py $(QUICKSTART) $(ARGS)

# the paper's settings; extra Hydra overrides in ARGS, e.g. make train ARGS="env=dmc/walker_walk"
train: $(STAMP)
	$(VENV)/bin/python recipes/mtc_sac.py $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV)
