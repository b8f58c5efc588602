#!/usr/bin/env bash
# Build and test the package as a ROS user does, in a clean temporary colcon workspace:
#   colcon build; colcon test (a fast subset); colcon test-result --verbose;
#   then, with install/setup.bash sourced, nodes started from the install space replay
#   synthetic trials into verdicts (.ci/colcon_smoke.py);
#   the same for a --symlink-install build, and for a build with mypy importable (the mypyc
#   compiled taxonomy; COLCON_MYPY, default Ubuntu 24.04's mypy==1.9.0) unless COLCON_MYPYC=0.
# colcon, rclpy (the pinned Jazzy wheels) and the runtime dependencies come from one venv,
# $COLCON_VENV (default .venv-colcon), which plays /opt/ros/jazzy + apt: it never has the
# package itself, nor mypy (a ROS machine without mypy builds pure Python).
# Environment: PY (python3), COLCON_VENV, RCBHT_SHARED (dev data for the tests that need it;
# they skip without), COLCON_TESTS (pytest node ids), COLCON_MYPYC=0, COLCON_KEEP=1 (keep the
# workspace), ROS_DOMAIN_ID.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PY:-python3}"
VENV="${COLCON_VENV:-$ROOT/.venv-colcon}"
# the fast subset colcon test runs: loading trials, the import checks, and the node executables
# as processes (they come from install/rcbht_monitor/lib/rcbht_monitor: rcbht_monitor.nodes.paths)
DEFAULT_TESTS="test/io/test_trials.py test/test_lint.py test/test_package_xml.py
  test/nodes/test_nodes.py::test_container_refuses_unknown_nodes
  test/nodes/test_nodes.py::test_parameters_from_yaml_and_remapping
  test/nodes/test_nodes.py::test_monitor_refuses_bad_model
  test/nodes/test_nodes.py::test_console_scripts_as_processes[separate]
  test/nodes/test_nodes.py::test_use_sim_time_with_player_clock
  test/nodes/test_nodes.py::test_launch_files_parse"
read -r -d '' -a TESTS <<< "${COLCON_TESTS:-$DEFAULT_TESTS}" || true

STEP_NAME="colcon check"
source "$ROOT/.ci/common.sh"

# ---------------------------------------------------------------- the venv (the "ROS install")
# it must have neither the package nor mypy (a ROS machine without mypy builds pure Python)
no_package_no_mypy() {
  if (cd / && "$VENV/bin/python" -c 'import rcbht_monitor' 2>/dev/null) || \
     (cd / && "$VENV/bin/python" -c 'import mypy' 2>/dev/null); then
    echo "colcon check: $VENV must have neither rcbht_monitor nor mypy" >&2
    return 1
  fi
}
REQS="$("$PY" "$ROOT/.ci/requirements.py" core ros test --override "$ROOT/.ci/requirements-colcon.txt")"
ensure_venv "$VENV" "$REQS" no_package_no_mypy

# ---------------------------------------------------------------- a clean ROS-like environment
unset RMW_IMPLEMENTATION ROS_LOCALHOST_ONLY PYTHONPATH PYTHONDONTWRITEBYTECODE COLCON_PREFIX_PATH \
  CMAKE_PREFIX_PATH VIRTUAL_ENV || true
export AMENT_PREFIX_PATH="$VENV"  # the underlay, as /opt/ros/jazzy/setup.bash would set it
export PATH="$VENV/bin:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 210 + $$ % 20 ))}"  # tests use 110..209
[ -n "${RCBHT_SHARED:-}" ] && [ -d "$RCBHT_SHARED" ] && RCBHT_SHARED="$(cd "$RCBHT_SHARED" && pwd)"
export RCBHT_SHARED="${RCBHT_SHARED:-/nonexistent}"

WS="$(mktemp -d "${TMPDIR:-/tmp}/rcbht_colcon.XXXXXX")"
export ROS_LOG_DIR="$WS/ros_log"
cleanup() {
  rc=$?
  "$VENV/bin/fastdds" shm clean >/dev/null 2>&1 || true
  if [ "${COLCON_KEEP:-0}" = 1 ] || [ "$rc" -ne 0 ]; then
    echo "colcon check: workspace kept at $WS"
  else
    rm -rf "$WS"
  fi
  exit "$rc"
}
trap cleanup EXIT

# the package's files as git sees them (tracked + untracked, not ignored; working-tree state)
SRC="$WS/src/rcbht_monitor"
mkdir -p "$SRC"
git -C "$ROOT" ls-files -z --cached --others --exclude-standard |
  while IFS= read -r -d '' f; do [ -f "$ROOT/$f" ] && printf '%s\0' "$f"; done |
  tar -C "$ROOT" --null -T - -cf - | tar -C "$SRC" -xf -
cd "$WS"
echo "colcon check: workspace $WS, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, colcon-core $(python -c \
  'import importlib.metadata as m; print(m.version("colcon-core"))')"

smoke() {  # smoke BUILD_NAME ARGS... : source that install space in a subshell, run the smoke
  local install="$WS/$1"; shift
  ( set +u; source "$install/setup.bash"; set -u
    cd "$WS" && python "$ROOT/.ci/colcon_smoke.py" --install "$install" --work "$WS/trials" "$@" )
}

# ---------------------------------------------------------------- 1. colcon build + test
step "colcon build (no mypy: pure Python)"
colcon build --base-paths src --event-handlers console_cohesion+
if find install -name '*.so' | grep -q .; then
  echo "colcon check: a build without mypy installed compiled modules" >&2
  exit 1
fi

step "colcon test ${TESTS[*]}"
set +e
colcon test --base-paths src --event-handlers console_cohesion+ --return-code-on-test-failure \
  --pytest-args "${TESTS[@]}"
test_rc=$?
colcon test-result --verbose || test_rc=1
# colcon takes pytest's 'no tests collected' (exit 5) as success: count the passed tests here
python - build/rcbht_monitor/pytest.xml <<'EOF' || test_rc=1
import sys
import xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "skipped", "errors", "failures")}
passed = n["tests"] - n["skipped"] - n["errors"] - n["failures"]
print(f"colcon test: {passed} passed of {n}")
sys.exit(0 if passed > 0 else "colcon test passed no test: failing")
EOF
set -e
[ "$test_rc" -eq 0 ] || { echo "colcon check: colcon test failed" >&2; exit 1; }

step "install space: nodes from install/rcbht_monitor/lib/rcbht_monitor"
smoke install --compiled no

# ---------------------------------------------------------------- 2. --symlink-install
step "colcon build --symlink-install"
colcon build --base-paths src --symlink-install --build-base build-symlink \
  --install-base install-symlink \
  --event-handlers console_cohesion-
smoke install-symlink --expect-under "$WS" --compiled no --quick

# ---------------------------------------------------------------- 3. with mypy importable
if [ "${COLCON_MYPYC:-1}" != 0 ]; then
  # colcon runs setup.py with whatever mypy is importable: on Ubuntu 24.04 python3-mypy's 1.9.0
  # (pip's build environment, make setup, has pyproject.toml's mypy==2.4.1)
  MYPY_REQ="${COLCON_MYPY:-mypy==1.9.0}"
  step "colcon build with $MYPY_REQ importable (mypyc compiles the taxonomy layers)"
  # COLCON_IGNORE: mypy 1.9 ships mypyc/lib-rt/setup.py, a package colcon would build too
  pip_q "$VENV/bin/pip" install -q --target "$WS/mypy" "$MYPY_REQ"
  touch "$WS/mypy/COLCON_IGNORE"
  PYTHONPATH="$WS/mypy" colcon build --base-paths src --build-base build-mypyc \
    --install-base install-mypyc \
    --event-handlers console_cohesion-
  smoke install-mypyc --compiled yes --quick
fi

step "passed"
