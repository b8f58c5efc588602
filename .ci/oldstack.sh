#!/usr/bin/env bash
# The monitor and predict tests on the scientific stack of Ubuntu 24.04's apt, which a ROS 2
# Jazzy user on apt has (numpy 1.26.4, scipy 1.11.4, scikit-learn 1.4.1.post1, ...:
# .ci/requirements-oldstack.txt), with the pinned Jazzy wheels; then `rcbht train` and
# `rcbht predict` with the bundle it wrote, on a few dev trials.
# venv: $OLDSTACK_VENV (default .venv-oldstack), the package installed editable (as make setup).
# Environment: PY (python3), RCBHT_SHARED (the dev data; the tests that need it skip without),
# OLDSTACK_TESTS (pytest arguments instead of the set below).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
PY="${PY:-python3}"
VENV="${OLDSTACK_VENV:-$ROOT/.venv-oldstack}"
# The set: what a Jazzy user runs on this stack (the online cores and the monitor against
# `rcbht predict`, the shipped bundle, predict's CLI, training, the numpy scorers against
# scikit-learn, the failure_monitor node and bags) and what touches numpy/scipy/scikit-learn/
# matplotlib most (trial loading, streaming encoder, anytime training, plots). Not the
# bundle-regeneration tests: a bundle trained on another scikit-learn is another model.
DEFAULT_TESTS="test/online/test_cores.py
  test/learn/test_default_model.py::test_default_bundle_loads_and_describes_itself
  test/learn/test_bundle.py test/learn/test_scoring.py test/features/test_prefix.py test/learn/test_policy.py test/evaluation/test_anytime.py test/io/test_trials.py
  test/learn/test_success_only.py test/online/test_segmenter.py
  test/taxonomy/test_encoder.py
  test/viz/test_trial_plot.py
  test/nodes/test_nodes.py::test_monitor_refuses_bad_model
  test/nodes/test_nodes.py::test_console_scripts_as_processes[separate]
  test/nodes/test_nodes.py::test_bag_replay_equals_folder
  test/nodes/test_nodes.py::test_use_sim_time_with_player_clock
  test/nodes/test_node_faults.py::test_failure_monitor_refuses_bad_bundle"
read -r -d '' -a TESTS <<< "${OLDSTACK_TESTS:-$DEFAULT_TESTS}" || true

STEP_NAME="old stack"
source "$ROOT/.ci/common.sh"
REQS="$("$PY" .ci/requirements.py core ros test --override .ci/requirements-oldstack.txt)"
ensure_venv "$VENV" "$REQS"
# the package itself, editable, without its pinned dependencies (re-installed like make setup)
if [ ! -f "$VENV/.installed" ] || [ -n "$(find setup.py pyproject.toml rcbht_monitor/taxonomy \
     -name '*.py' -newer "$VENV/.installed" -o -name pyproject.toml -newer "$VENV/.installed" \
     | head -1)" ]; then
  step "pip install --no-deps -e ."
  pip_q "$VENV/bin/pip" install -q --no-deps -e .
  touch "$VENV/.installed"
fi
"$VENV/bin/pip" check 2> >(grep -v 'is ignored' >&2)
(cd / && "$VENV/bin/python" -c '
import matplotlib, numpy, scipy, sklearn, joblib
print("old stack: numpy", numpy.__version__, "scipy", scipy.__version__, "scikit-learn",
      sklearn.__version__, "joblib", joblib.__version__, "matplotlib", matplotlib.__version__)')

unset RMW_IMPLEMENTATION ROS_LOCALHOST_ONLY AMENT_PREFIX_PATH || true
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOG_DIR="${ROS_LOG_DIR:-${TMPDIR:-/tmp}/rcbht_oldstack_ros_log}"
[ -n "${RCBHT_SHARED:-}" ] && [ -d "$RCBHT_SHARED" ] && RCBHT_SHARED="$(cd "$RCBHT_SHARED" && pwd)"
export RCBHT_SHARED="${RCBHT_SHARED:-$ROOT/../shared}"

step "pytest ${TESTS[*]}"
set +e
"$VENV/bin/python" -m pytest "${TESTS[@]}"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "old stack: pytest collected no tests: failing" >&2
  rc=1
fi

DATA="$RCBHT_SHARED/data/hiro_snap"
step "rcbht train + predict on a few dev trials"
train_rc=0
if [ -d "$DATA" ]; then
  work="$(mktemp -d "${TMPDIR:-/tmp}/rcbht_oldstack.XXXXXX")"
  for ds in SIM_HIRO_ONE_SA_SUCCESS SIM_HIRO_ONE_SA_ERROR_CHARAC REAL_HIRO_ONE_SA_SUCCESS \
            REAL_HIRO_ONE_SA_ERROR_CHARAC; do
    mkdir -p "$work/data/$ds"
    # every 12th trial of each dataset (3 to 17 per dataset, 34 in all)
    find "$DATA/$ds" -mindepth 1 -maxdepth 1 -type d | sort | awk 'NR % 12 == 1' |
      while read -r t; do ln -s "$t" "$work/data/$ds/"; done
  done
  if "$VENV/bin/rcbht" train "$work/data" -o "$work/model.joblib" --seed 0 --quiet \
       2> "$work/train.log" &&
     "$VENV/bin/rcbht" predict --model "$work/model.joblib" --json "$work/data" \
       > "$work/predict.jsonl" 2> "$work/predict.log" &&
     "$VENV/bin/python" - "$work/predict.jsonl" <<'EOF'
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
verdicts = [r for r in rows if r["checkpoint"] != "alarm"]
assert verdicts and {r["verdict"] for r in verdicts} <= {"success", "failure"}, rows[:5]
print(f"old stack: rcbht train + predict: {len(verdicts)} verdicts on "
      f"{len({r['trial'] for r in verdicts})} trials")
EOF
  then
    rm -rf "$work"
  else
    train_rc=1
    tail -n 20 "$work"/*.log >&2 || true
    echo "old stack: rcbht train/predict failed (files kept in $work)" >&2
  fi
else
  echo "old stack: no dev data at $DATA: train check skipped"
fi

step "done: pytest exit $rc, train check exit $train_rc"
[ "$rc" -eq 0 ] && [ "$train_rc" -eq 0 ]
