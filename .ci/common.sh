# Sourced by colcon_check.sh and oldstack.sh: quiet pip, step headers, the venv from a
# requirements list. Needs PY, and STEP_NAME for the headers.
T0=$SECONDS

# pip without the machine's notes about index folders it does not have
pip_q() { "$@" 2> >(grep -v 'is ignored: it is neither a file nor a directory' >&2); }
step() { echo; echo "=== $STEP_NAME: $* ($(( SECONDS - T0 )) s)"; }

# ensure_venv VENV REQS [CHECK]: (re)create VENV with the requirements REQS (a pip
# requirements text) unless it was made from exactly them; CHECK (a command) runs after the
# install and must succeed before the venv counts as made
ensure_venv() {
  local venv=$1 reqs=$2 check=${3:-true}
  [ -x "$venv/bin/python" ] && [ "$(cat "$venv/.requirements" 2>/dev/null)" = "$reqs" ] && return 0
  step "venv $venv"
  rm -rf "$venv"
  "$PY" -m venv "$venv"
  pip_q "$venv/bin/pip" install -q --upgrade pip
  printf '%s\n' "$reqs" > "$venv/requirements.txt"
  pip_q "$venv/bin/pip" install -q -r "$venv/requirements.txt"
  "$check" || exit 1
  printf '%s' "$reqs" > "$venv/.requirements"
}
