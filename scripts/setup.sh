#!/usr/bin/env bash
# scripts/setup.sh — one-command, idempotent set-up of the CTAMD suite.
#
#   bash scripts/setup.sh             check prerequisites, create/update .venv,
#                                     patch the ROS wheels' CMake exports,
#                                     colcon-build ros_ws (skipped when unchanged)
#   bash scripts/setup.sh --relock    re-resolve requirements/base.in into the
#                                     lock file of the chosen Python, then set up
#   bash scripts/setup.sh --lock-only only --relock (leaves .venv alone; use
#                                     with CTAMD_PYTHON to lock another version)
#   bash scripts/setup.sh --no-build  stop after the Python environment
#   bash scripts/setup.sh --force     ignore the stamps (reinstall + rebuild)
#
# Environment knobs: CTAMD_PYTHON=/path/to/python3.x  (interpreter to use),
#                    CTAMD_COLCON_ARGS="..."          (extra `colcon build` args).
# ROS 2 comes from the PyPI ros-jazzy-* wheels (see docs/design.md, part 3); for a
# real /opt/ros/jazzy install see docs/running.md.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
WS="$ROOT/ros_ws"
REQ="$ROOT/requirements"
# Bump when the install/patch/build logic changes, to invalidate old stamps.
SETUP_VERSION=1

log() { printf '[setup] %s\n' "$*"; }
# pip, minus the noise of this machine's optional local indexes.
pip_q() {
  local py="$1"; shift
  "$py" -m pip "$@" 2>&1 | { grep --line-buffered -v 'is ignored: it is neither a file nor a directory' || true; }
  return "${PIPESTATUS[0]}"
}
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

RELOCK=0; LOCK_ONLY=0; BUILD=1; FORCE=0
for arg in "$@"; do
  case "$arg" in
    --relock) RELOCK=1 ;;
    --lock-only) RELOCK=1; LOCK_ONLY=1 ;;
    --no-build) BUILD=0 ;;
    --force) FORCE=1 ;;
    -h|--help) sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown option '$arg' (try --help)" ;;
  esac
done

T0=$SECONDS
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1 DEBIAN_FRONTEND=noninteractive

# Serialise concurrent runs (two test runs must not pip-install or colcon-build
# into the same tree at once).
exec 9>"$ROOT/.setup.lock"
if command -v flock >/dev/null 2>&1; then
  if ! flock -n 9; then
    log "another setup.sh is running in $ROOT; waiting for it ..."
    flock 9
  fi
fi

# ---------------------------------------------------------------- prerequisites
IS_ROOT=0; [ "$(id -u)" = 0 ] && IS_ROOT=1
APT_UPDATED=0
apt_install() {  # apt_install PKG... — install Debian packages, or say how to.
  if [ "$IS_ROOT" = 1 ] && command -v apt-get >/dev/null 2>&1; then
    log "installing Debian packages: $*"
    if [ "$APT_UPDATED" = 0 ]; then apt-get update -qq; APT_UPDATED=1; fi
    apt-get install -y -qq --no-install-recommends "$@" >/dev/null
  else
    die "missing prerequisites; install them with:  sudo apt-get update && sudo apt-get install -y $*"
  fi
}

log "checking prerequisites (cmake, g++, make, git)"
missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v g++ >/dev/null 2>&1 || missing+=(g++)
command -v make >/dev/null 2>&1 || missing+=(make)
command -v git >/dev/null 2>&1 || missing+=(git)
if [ "${#missing[@]}" -gt 0 ]; then apt_install "${missing[@]}"; fi

# python_ok EXE MINOR — EXE runs, is CPython 3.MINOR, and has venv, ensurepip
# and the C headers (rosidl builds Python extension modules).
python_ok() {
  "$1" - "$2" >/dev/null 2>&1 <<'EOF'
import os, sys, sysconfig
import venv, ensurepip  # noqa: F401  (Debian splits these into python3-venv)
assert sys.implementation.name == 'cpython'
assert sys.version_info[:2] == (3, int(sys.argv[1]))
assert os.path.exists(os.path.join(sysconfig.get_paths()['include'], 'Python.h'))
EOF
}

# find_python MINOR — print the first usable interpreter for 3.MINOR.
find_python() {
  local minor="$1" c prefix
  local -a cands=()
  if command -v "python3.$minor" >/dev/null 2>&1; then cands+=("$(command -v "python3.$minor")"); fi
  if command -v pyenv >/dev/null 2>&1; then
    prefix="$(pyenv prefix "3.$minor" 2>/dev/null || true)"
    [ -n "$prefix" ] && cands+=("$prefix/bin/python3.$minor")
  fi
  for c in $(ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3."$minor"* 2>/dev/null | sort -rV); do
    cands+=("$c/bin/python3.$minor")
  done
  cands+=("/usr/local/bin/python3.$minor" "/usr/bin/python3.$minor")
  for c in "${cands[@]}"; do
    [ -x "$c" ] || continue
    if python_ok "$c" "$minor"; then printf '%s\n' "$c"; return 0; fi
  done
  return 1
}

PY=""
if [ -n "${CTAMD_PYTHON:-}" ]; then
  for m in 12 11; do
    if python_ok "$CTAMD_PYTHON" "$m"; then PY="$CTAMD_PYTHON"; fi
  done
  [ -n "$PY" ] || die "CTAMD_PYTHON=$CTAMD_PYTHON is not a usable CPython 3.12/3.11 (with venv, ensurepip and headers)"
else
  PY="$(find_python 12 || find_python 11 || true)"
  if [ -z "$PY" ] && [ -x /usr/bin/python3.11 ] && [ "$IS_ROOT" = 1 ]; then
    # Debian 12's own python3 is 3.11 but ships venv and headers separately.
    apt_install python3-venv python3-dev
    PY="$(find_python 11 || true)"
  fi
fi
if [ -z "$PY" ]; then
  die "no usable Python 3.12 or 3.11 (CPython with venv, ensurepip and headers) found.
  Fix one of:  pyenv install 3.12   (then re-run; or set CTAMD_PYTHON=/path/to/python3.12)
               sudo apt-get install -y python3 python3-venv python3-dev   (Debian 12: Python 3.11)"
fi
PYVER="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
PYTAG="cp${PYVER/./}"
log "python: $PY ($("$PY" -c 'import sys; print(sys.version.split()[0])'))"
[ "$PYVER" = 3.12 ] || [ -n "${CTAMD_PYTHON:-}" ] || log "note: Python 3.12 not found, falling back to $PYVER"

# ---------------------------------------------------------------- relock
LOCK="$REQ/lock-$PYTAG.txt"
if [ "$RELOCK" = 1 ]; then
  log "re-resolving $REQ/base.in for $PYTAG (fresh temporary venv) ..."
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  "$PY" -m venv "$tmp/venv"
  pip_q "$tmp/venv/bin/python" install -q --upgrade pip
  pip_q "$tmp/venv/bin/python" install -q -r "$REQ/base.in"
  "$tmp/venv/bin/python" -m pip check
  "$tmp/venv/bin/python" -m pip inspect 2>/dev/null > "$tmp/inspect.json"
  "$tmp/venv/bin/python" - "$tmp/inspect.json" "$LOCK" "$PYVER" <<'EOF'
import json, sys, datetime
report, out, pyver = sys.argv[1:]
rows = []
for d in json.load(open(report))['installed']:
    # Keep only what pip installed: the ROS wheels also carry nested
    # *.egg-info of their own (rclpy==7.1.5, std_msgs==...), which are not
    # installable distributions on PyPI.
    if d.get('installer') != 'pip':
        continue
    rows.append((d['metadata']['name'].lower(), d['metadata']['version']))
rows.sort(key=lambda r: (r[0] != 'pip', r[0]))
with open(out, 'w') as f:
    f.write('# Exact pins for CPython %s, generated by `bash scripts/setup.sh --relock`\n' % pyver)
    f.write('# from requirements/base.in on %s. Installed with pip --no-deps.\n'
            % datetime.date.today().isoformat())
    for name, ver in rows:
        f.write('%s==%s\n' % (name, ver))
print('[setup] wrote %s (%d packages)' % (out, len(rows)))
EOF
  rm -rf "$tmp"; trap - EXIT
  if [ "$LOCK_ONLY" = 1 ]; then log "done (--lock-only) in $((SECONDS - T0)) s"; exit 0; fi
fi
[ -f "$LOCK" ] || die "no lock file for $PYTAG ($LOCK); create it with: bash scripts/setup.sh --relock"

# ---------------------------------------------------------------- venv
# A venv is not relocatable: its activate script and entry points name its
# path, so a moved repo gets a new one.
venv_ok() {
  [ -x "$VENV/bin/python" ] && python_ok "$VENV/bin/python" "${PYVER#3.}" &&
    grep -qF "$VENV" "$VENV/bin/activate" 2>/dev/null
}
if [ -d "$VENV" ] && ! venv_ok; then
  log "existing .venv is broken, moved or not Python $PYVER; recreating it"
  rm -rf "$VENV"
fi
if [ ! -d "$VENV" ]; then
  log "creating venv at .venv"
  "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"

# ---------------------------------------------------------------- packages
PIP_STAMP="$VENV/.ctamd-pip-stamp"
want_pip_stamp="v$SETUP_VERSION $(sha256sum "$LOCK" | cut -d' ' -f1) $("$VPY" -c 'import sys; print(sys.version.split()[0])') $VENV"
if [ "$FORCE" = 0 ] && [ -f "$PIP_STAMP" ] && [ "$(cat "$PIP_STAMP")" = "$want_pip_stamp" ]; then
  log "python packages up to date (lock $(basename "$LOCK") unchanged)"
else
  rm -f "$PIP_STAMP"
  pip_pin="$(grep -E '^pip==' "$LOCK" || true)"
  if [ -n "$pip_pin" ] && [ "pip==$("$VPY" -m pip --version | awk '{print $2}')" != "$pip_pin" ]; then
    log "installing $pip_pin"
    pip_q "$VPY" install -q "$pip_pin"
  fi
  log "installing pinned packages from requirements/$(basename "$LOCK") (this takes a minute on a cold cache) ..."
  grep -vE '^pip==' "$LOCK" > "$VENV/.ctamd-lock-nopip.txt"
  pip_q "$VPY" install -q --no-deps -r "$VENV/.ctamd-lock-nopip.txt"
  "$VPY" -m pip check >/dev/null || { "$VPY" -m pip check || true; die "pip check failed: the lock file is inconsistent; run --relock"; }
  echo "$want_pip_stamp" > "$PIP_STAMP"
  log "python packages installed"
fi

# ---------------------------------------------------------------- CMake export fix
# The ros-jazzy wheels were built in a manylinux image: their
# export_*__rosidl_generator_pyExport.cmake files (and the ament index's
# parent_prefix_path entries) hard-code /opt/python/cpXY-cpXY/... paths.
# Point them at this venv's Python and numpy include dirs. Idempotent.
"$VPY" - "$VENV" <<'EOF'
import os, re, sys, sysconfig
import numpy
venv = sys.argv[1]
py_inc = sysconfig.get_paths()['include']
np_inc = numpy.get_include()
tag = r'/opt/python/cp3\d+-cp3\d+[a-z]*'
subs = [
    (re.compile(tag + r'/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include'), np_inc),
    (re.compile(tag + r'/include/python3\.\d+[a-z]*'), py_inc),
]
leftover = re.compile(tag)
changed = 0
def patch(path, whole_prefix=False):
    global changed
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except (UnicodeDecodeError, OSError):
        return
    if '/opt/python/' not in text:
        return
    new = text
    for rx, rep in subs:
        new = rx.sub(lambda m: rep, new)
    if whole_prefix:
        new = leftover.sub(lambda m: venv, new)
    elif leftover.search(new):
        print('[setup] warning: unpatched /opt/python path left in %s' % path)
    if new != text:
        with open(path, 'w', encoding='utf-8') as f:
            f.write(new)
        changed += 1
share = os.path.join(venv, 'share')
for dirpath, dirnames, filenames in os.walk(share):
    for fn in filenames:
        if fn.endswith('.cmake'):
            patch(os.path.join(dirpath, fn))
ppp = os.path.join(share, 'ament_index', 'resource_index', 'parent_prefix_path')
if os.path.isdir(ppp):
    for fn in os.listdir(ppp):
        patch(os.path.join(ppp, fn), whole_prefix=True)
for sub in ('lib/cmake', 'lib/pkgconfig'):
    d = os.path.join(venv, sub)
    for dirpath, dirnames, filenames in os.walk(d):
        for fn in filenames:
            patch(os.path.join(dirpath, fn))
if changed:
    print('[setup] CMake export fix: rewrote /opt/python paths in %d files '
          '(python include %s, numpy include %s)' % (changed, py_inc, np_inc))
else:
    print('[setup] CMake export fix: already applied')
EOF

# ---------------------------------------------------------------- colcon build
if [ "$BUILD" = 0 ]; then
  log "done (--no-build) in $((SECONDS - T0)) s"
  exit 0
fi
if [ -z "$(find "$WS/src" -name package.xml -not -path '*/.*' 2>/dev/null | head -n 1)" ]; then
  log "no ROS packages under ros_ws/src yet; skipping colcon build"
  log "done in $((SECONDS - T0)) s"
  exit 0
fi

COLCON_ARGS=(--symlink-install --parallel-workers "$(nproc 2>/dev/null || echo 2)"
             --cmake-args -DBUILD_TESTING=OFF "-DPython3_EXECUTABLE=$VPY" "-DPYTHON_EXECUTABLE=$VPY")
# shellcheck disable=SC2206
[ -n "${CTAMD_COLCON_ARGS:-}" ] && COLCON_ARGS+=(${CTAMD_COLCON_ARGS})

# Stamp of what the build depends on: the venv, the colcon arguments and the
# files of the packages (folders with a package.xml). With --symlink-install
# the .py modules of ament_python packages are live (build/PKG/PKG links to
# the source folder), so of those only setup.py and the __init__.py paths (the
# package layout) count; test/ folders and caches never count.
BUILD_STAMP="$WS/build/.ctamd-build-stamp"
want_build_stamp="$("$VPY" - "$WS/src" "$want_pip_stamp ${COLCON_ARGS[*]}" <<'EOF'
import hashlib, os, sys
src, extra = sys.argv[1:]
h = hashlib.sha256(extra.encode())
def skip_dir(d):
    return d.startswith('.') or d in ('__pycache__', 'test', 'build', 'install', 'log') \
        or d.endswith('.egg-info')
pkgs = []
for dirpath, dirnames, filenames in os.walk(src):
    dirnames[:] = sorted(d for d in dirnames if not skip_dir(d))
    if 'package.xml' in filenames or 'COLCON_IGNORE' in filenames:
        if 'package.xml' in filenames and 'COLCON_IGNORE' not in filenames:
            pkgs.append(dirpath)
        dirnames[:] = []
for pkg in pkgs:
    try:
        is_py = 'ament_python' in open(os.path.join(pkg, 'package.xml')).read()
    except OSError:
        is_py = False
    for dirpath, dirnames, filenames in os.walk(pkg):
        dirnames[:] = sorted(d for d in dirnames if not skip_dir(d))
        for fn in sorted(filenames):
            if fn.startswith('.') or fn.endswith(('.pyc', '~', '.swp')):
                continue
            path = os.path.join(dirpath, fn)
            rel = os.path.relpath(path, src).encode()
            if is_py and fn.endswith('.py') and fn != 'setup.py':
                if fn == '__init__.py':
                    h.update(rel + b'\0')
                continue
            h.update(rel + b'\0')
            try:
                with open(path, 'rb') as f:
                    h.update(hashlib.sha256(f.read()).digest())
            except OSError:
                pass
print(h.hexdigest())
EOF
)"

if [ "$FORCE" = 0 ] && [ -f "$BUILD_STAMP" ] && [ -f "$WS/install/setup.bash" ] &&
   [ "$(cat "$BUILD_STAMP")" = "$want_build_stamp" ]; then
  log "ros_ws up to date (sources unchanged); skipping colcon build"
else
  # A different interpreter leaves stale CMake caches behind: start clean.
  PYID="$("$VPY" -c 'import sys; print(sys.version.split()[0], sys.prefix)')"
  if [ -f "$WS/build/.ctamd-python" ] && [ "$(cat "$WS/build/.ctamd-python")" != "$PYID" ]; then
    log "python changed since the last build; removing ros_ws/build and ros_ws/install"
    rm -rf "$WS/build" "$WS/install"
  fi
  log "colcon build in ros_ws (${COLCON_ARGS[*]}) ..."
  (
    # A clean environment: the venv only, not this workspace's own install
    # (colcon warns about, and can mis-resolve, a workspace overlaid on itself).
    unset COLCON_PREFIX_PATH PYTHONPATH AMENT_CURRENT_PREFIX
    export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    export MAKEFLAGS="-j$(nproc 2>/dev/null || echo 2)"
    cd "$WS"
    set +e
    colcon build "${COLCON_ARGS[@]}" 2>&1 |
      grep --line-buffered -v "doesn't contain any 'local_setup.\*' files"
    exit "${PIPESTATUS[0]}"
  ) || die "colcon build failed (logs in ros_ws/log/latest_build)"
  mkdir -p "$WS/build"
  echo "$PYID" > "$WS/build/.ctamd-python"
  echo "$want_build_stamp" > "$BUILD_STAMP"
fi
log "done in $((SECONDS - T0)) s"
