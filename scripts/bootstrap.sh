#!/usr/bin/env bash
# Bootstrap a fresh machine: .venv with CPython 3.12, pinned deps, colcon build.
# Sourced by run.sh and test.sh. Idempotent: when requirements.txt and ros2_ws/src are
# unchanged since the last run it only sources the environment (well under 5 s).
# Sourced: remember the caller's shell options and restore them at the end.
_drillarm_saved_opts="$(set +o)"
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP_DIR="$VENV/.drillarm"

say() { echo "[bootstrap] $*" >&2; }

find_python312() {
  # 1) an explicit choice, 2) python3.12 on PATH (Ubuntu 24.04), 3) pyenv's 3.12.x.
  if [[ -n "${DRILLARM_PYTHON:-}" ]]; then echo "$DRILLARM_PYTHON"; return 0; fi
  if command -v python3.12 >/dev/null 2>&1 && python3.12 -c 'import sys; assert sys.version_info[:2]==(3,12)' 2>/dev/null; then
    command -v python3.12; return 0
  fi
  if command -v pyenv >/dev/null 2>&1; then
    local v
    v="$(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.[0-9]+)?$' | sort -V | tail -n1 || true)"
    if [[ -n "$v" ]]; then echo "$(pyenv root)/versions/$v/bin/python3.12"; return 0; fi
  fi
  for p in /usr/bin/python3.12 /usr/local/bin/python3.12; do
    [[ -x "$p" ]] && { echo "$p"; return 0; }
  done
  return 1
}

ensure_venv() {
  if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c 'import sys; assert sys.version_info[:2]==(3,12)' 2>/dev/null; then
    local py
    if ! py="$(find_python312)"; then
      cat >&2 <<'MSG'
[bootstrap] ERROR: CPython 3.12 is required (the ROS 2 Jazzy wheels on PyPI are built for 3.12 only).
  Ubuntu 24.04:  sudo apt-get install python3.12 python3.12-venv
  pyenv:         pyenv install 3.12
  or point DRILLARM_PYTHON at a python3.12 executable and run again.
MSG
      exit 2
    fi
    say "creating .venv with $py"
    rm -rf "$VENV"
    "$py" -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
  fi
  mkdir -p "$STAMP_DIR"
  local want have
  want="$(sha256sum "$ROOT/requirements.txt" | cut -d' ' -f1)"
  have="$(cat "$STAMP_DIR/requirements.sha" 2>/dev/null || true)"
  if [[ "$want" != "$have" ]]; then
    say "installing pinned dependencies (requirements.txt)"
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$ROOT/requirements.txt"
    echo "$want" > "$STAMP_DIR/requirements.sha"
    rm -f "$STAMP_DIR/build.sha"
  fi
}

src_hash() {
  # Only what colcon turns into the install tree: package metadata, setup files, data
  # files and the list of modules (symlink install makes module edits live).
  (cd "$ROOT/ros2_ws/src" && find . -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \
      -o -name '*.yaml' -o -name 'resource' -o -path '*/resource/*' -o -name '*.py' \) -printf '%p\n' | sort;
   cd "$ROOT/ros2_ws/src" && cat $(find . -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \) | sort)) \
    | sha256sum | cut -d' ' -f1
}

ensure_build() {
  local want have
  want="$(src_hash)"
  have="$(cat "$STAMP_DIR/build.sha" 2>/dev/null || true)"
  if [[ "$want" != "$have" || ! -f "$ROOT/ros2_ws/install/setup.bash" ]]; then
    say "colcon build (ros2_ws)"
    (cd "$ROOT/ros2_ws" && PATH="$VENV/bin:$PATH" "$VENV/bin/colcon" build --symlink-install \
        --event-handlers console_cohesion- summary- >"$STAMP_DIR/colcon.log" 2>&1) || {
      cat "$STAMP_DIR/colcon.log" >&2; say "ERROR: colcon build failed"; exit 3; }
    prune_stale_executables
    echo "$want" > "$STAMP_DIR/build.sha"
  fi
}

prune_stale_executables() {
  # colcon never deletes an installed executable whose console_scripts entry went away (e.g. one
  # that moved to another package, issue 11): remove those, so `ros2 run` cannot find them.
  local lib pkg eps exe
  for lib in "$ROOT"/ros2_ws/install/*/lib/*/; do
    pkg="$(basename "$lib")"
    eps="$ROOT/ros2_ws/build/$pkg/$pkg.egg-info/entry_points.txt"
    [[ -d "$ROOT/ros2_ws/src/$pkg" ]] || continue
    for exe in "$lib"*; do
      [[ -f "$exe" && "$(basename "$exe")" != python* ]] || continue
      if [[ ! -f "$eps" ]] || ! grep -qE "^$(basename "$exe") *=" "$eps"; then
        say "removing $exe (no console_scripts entry of $pkg any more)"
        rm -f "$exe"
      fi
    done
  done
}

activate() {
  # shellcheck disable=SC1091
  source "$VENV/bin/activate"
  set +u
  # shellcheck disable=SC1091
  source "$ROOT/ros2_ws/install/setup.bash"
  set -u
  # The ROS wheels install their share/ (message definitions, ament index) into the venv.
  case ":${AMENT_PREFIX_PATH:-}:" in *":$VENV:"*) ;; *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VENV";; esac
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  # numba's cache of a kernel is keyed by its own file only: a kernel that calls one from another file
  # would keep a stale copy of it. So the cache directory is keyed by all the kernel sources together.
  # (a directory the user chose is kept; ours is re-keyed on every activation)
  if [[ -z "${NUMBA_CACHE_DIR:-}" || "$NUMBA_CACHE_DIR" == "$VENV/.numba_cache"* ]]; then
    local key
    key=$(cat $(grep -l "@njit" "$ROOT"/ros2_ws/src/*/*/*.py | sort) </dev/null | sha1sum | cut -c1-12)
    export NUMBA_CACHE_DIR="$VENV/.numba_cache/$key"
  fi
}

ensure_kernels() {
  # Compile the numba kernels once into the keyed cache (scripts/warm_kernels.py says why); a
  # directory the user chose is theirs to fill.
  [[ "$NUMBA_CACHE_DIR" == "$VENV/.numba_cache"* && ! -f "$NUMBA_CACHE_DIR/.warm" ]] || return 0
  say "compiling the numba kernels (once per change of a kernel source, ~1 min)"
  python "$ROOT/scripts/warm_kernels.py" >&2 || { say "ERROR: compiling the kernels failed"; exit 4; }
  mkdir -p "$NUMBA_CACHE_DIR" && touch "$NUMBA_CACHE_DIR/.warm"
}

ensure_bytecode() {
  # Byte-compile the workspace's own modules (skips the up-to-date ones: ~0.2 s). Python writes them
  # on first import only where PYTHONDONTWRITEBYTECODE is unset; where it is set (as in this
  # machine's shells) every node process compiled its ~60 drillarm modules from source again
  # (0.2-0.3 s of CPU per process start).
  python -m compileall -q -j 0 "$ROOT/ros2_ws/src" "$ROOT/test" "$ROOT/scripts" >/dev/null \
    || say "WARNING: byte-compiling the workspace failed (it still runs from source)"
}

# One bootstrap at a time per checkout (parallel shells/tests must not race colcon).
exec {_drillarm_lock_fd}>"$ROOT/.bootstrap.lock"
flock "$_drillarm_lock_fd"
ensure_venv
ensure_build
activate
ensure_bytecode
ensure_kernels
flock -u "$_drillarm_lock_fd"
exec {_drillarm_lock_fd}>&-
eval "$_drillarm_saved_opts"
unset _drillarm_saved_opts
