# Set-up and the two README commands. `make demo` and `make test` create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
SHARED ?= ../shared
export ROS_LOG_DIR ?= $(CURDIR)/.ros_log
export PYTHONDONTWRITEBYTECODE = 1

.PHONY: setup demo test test-fast colcon test-oldstack lint params bench record-check model evaluate anytime operator calibrate-check learning-curve slow-sensor clean

# re-installed when a taxonomy source changes: pip compiles its rule layers with mypyc (setup.py)
$(BIN)/.installed: setup.py pyproject.toml $(wildcard rcbht_monitor/taxonomy/*.py)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[core,ros,test]'
	touch $@

setup: $(BIN)/.installed

demo: setup
	$(BIN)/python -m rcbht_monitor.nodes.demo --shared $(SHARED)

test: setup
	$(BIN)/python -m pytest

# the edit-test loop: every ROS-free test but those marked slow (whole dev data, retraining)
test-fast: setup
	$(BIN)/python -m pytest -m "not ros and not slow" -q

# colcon build + colcon test (a fast subset) in a temporary workspace, then nodes started from
# its install space replay synthetic trials (.ci/colcon_check.sh; venv .venv-colcon)
colcon:
	RCBHT_SHARED="$(abspath $(SHARED))" PY="$(PY)" bash .ci/colcon_check.sh

# the monitor and predict tests + rcbht train on Ubuntu 24.04's numpy/scipy/scikit-learn
# (.ci/oldstack.sh; venv .venv-oldstack)
test-oldstack:
	RCBHT_SHARED="$(abspath $(SHARED))" PY="$(PY)" bash .ci/oldstack.sh

lint: setup
	$(BIN)/ruff check rcbht_monitor test scripts launch benchmarks

# config/monitor.yaml from the nodes' parameter declarations (a test fails when it is stale)
params: setup
	$(BIN)/python -m rcbht_monitor.nodes.params_file config/monitor.yaml

bench: setup
	$(BIN)/python benchmarks/offline.py $(SHARED)/data/hiro_snap

# the trial recorder at 1 kHz for 10 minutes: every published sample in the bags
# (RECORD_SECONDS=30 for a short run)
RECORD_SECONDS ?= 600
record-check: setup
	$(BIN)/python benchmarks/record.py --duration $(RECORD_SECONDS)

# regenerate the shipped default model bundle (same verdicts, p_failure within 1e-9, on any CPU;
# the noisy and 1 kHz / 500 Hz copies make the verdicts robust to sensor noise and rate)
model: setup
	$(BIN)/rcbht train $(SHARED)/data/hiro_snap -o rcbht_monitor/data/default_model.npz --seed 0 --augment-noise 4

# the evaluation the README quotes (11-45 minutes on 2 cores)
evaluate: setup
	$(BIN)/rcbht evaluate $(SHARED)/data/hiro_snap --protocol all --out out/evaluation

# anytime detection: delay and false-alarm rate by repeated CV (4-12 minutes)
anytime: setup
	$(BIN)/rcbht evaluate $(SHARED)/data/hiro_snap --protocol anytime --repeats 10 --out out/anytime

# the operator's latched alarm per trial, out of fold: stratified CV, leave one recording
# session out, and the failures by deviation magnitude with the calibration (7-20 minutes;
# also part of `make evaluate`)
operator: setup
	$(BIN)/rcbht evaluate $(SHARED)/data/hiro_snap --protocol operator --repeats 10 --out out/operator

# rcbht calibrate validated on the dev trials: thresholds against the published ones, forces
# x10 and x0.1, and the CV balanced accuracy with each threshold set (about 10 minutes); then
# a hidden-like sensor (per-axis scales, 1 kHz and 500 Hz, noise) and its check (~2 minutes)
calibrate-check: setup
	$(BIN)/python benchmarks/calibration.py $(SHARED)/data/hiro_snap --repeats 5
	$(BIN)/python benchmarks/calibration.py $(SHARED)/data/hiro_snap --hidden --trials 64 --folds 3

# a new team's learning curve: 5/10/20/all successes x 0/2/5/10/20 failures, 5 seeds, the
# successes held out by session; dev SIM and the synthetic task (5-8 minutes on 2 cores)
learning-curve: setup
	$(BIN)/python benchmarks/learning_curve.py $(SHARED)/data/hiro_snap --seeds 5 --out out/learning_curve

# a 100 Hz sensor: the 10 ms task trained on 100 Hz trials against the 5 ms task at 200 Hz
# (every SIM success and 30 SIM failures, out of fold; about 3 minutes on 2 cores)
slow-sensor: setup
	$(BIN)/python benchmarks/slow_sensor.py $(SHARED)/data/hiro_snap --failures 30 --repeats 3

clean:
	rm -rf $(VENV) .venv-colcon .venv-oldstack .ros_log .pytest_cache *.egg-info build *.so \
		rcbht_monitor/taxonomy/*.so rcbht_monitor/taxonomy/_built_from.json
