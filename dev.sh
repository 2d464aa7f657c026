#!/bin/sh
# Set up everything hgcli needs on a Debian-like machine with Python 3.11, then run a job.
#   sh dev.sh demo    the pipeline on the shipped example session
#   sh dev.sh test    lint, type checks and the whole test suite (what CI runs)
#   sh dev.sh setup   only the set-up
#   sh dev.sh lock    resolve the newest allowed versions afresh and write constraints.txt
#   sh dev.sh latest  lint, type checks and tests in .venv-latest, on the newest allowed
#                     versions (drift seen on purpose; constraints.txt is not touched)
# The set-up installs exactly the versions in constraints.txt, so a check that passes today
# passes on any day; the ranges in pyproject.toml are what a wheel install gets.
# Needs nothing but sh and Python 3.11+; as root it installs the system packages it lacks
# (libusb-1.0, EGL, GL and X11 libraries for open3d; python3-venv; Debian's ROS 1, rviz and
# Xvfb for the interop tests) with apt-get, otherwise it says what to install.
set -eu
cd "$(dirname "$0")"
VENV=.venv
BIN=$VENV/bin
PIP_VERSION=26.3.1

find_python() {
    for candidate in ${PYTHON:-} python3.11 python3.12 python3.13 python3; do
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
            echo "$candidate"
            return 0
        fi
    done
    return 1
}

apt_install() {
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "installing $* with apt-get"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
    else
        echo "error: hgcli needs the system package(s) $*: run 'sudo apt-get install $*', then 'sh dev.sh setup' again" >&2
        exit 1
    fi
}

setup() {
    python=$(find_python) || {
        echo "error: hgcli needs Python 3.11 or newer; install it or set PYTHON=/path/to/python3.11" >&2
        exit 1
    }
    # open3d's wheel links against these system libraries (a bare Debian lacks them all).
    missing=""
    for pair in libusb-1.0.so.0:libusb-1.0-0 libEGL.so.1:libegl1 libGL.so.1:libgl1 \
        libX11.so.6:libx11-6 libgomp.so.1:libgomp1; do
        soname=${pair%%:*}
        if ! ldconfig -p 2>/dev/null | grep -q "$soname"; then
            missing="$missing ${pair#*:}"
        fi
    done
    if [ -n "$missing" ]; then
        # shellcheck disable=SC2086
        apt_install $missing
    fi
    # The real ROS 1 the interop tests run the bags through (Debian 12 packages it; run as
    # subprocesses of the system's python3). Without root the tests skip and say so.
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 &&
        ! { command -v rosbag && command -v roscore && command -v rviz &&
            command -v Xvfb && [ -x /usr/bin/import ] &&
            [ -d /usr/lib/python3/dist-packages/resource_retriever ] &&
            [ -d /usr/lib/python3/dist-packages/tf2_msgs ]; } >/dev/null 2>&1; then
        apt-get update -qq || true
        if apt-cache show ros-core >/dev/null 2>&1; then
            apt_install ros-core python3-rosbag python3-rospy python3-roslz4 \
                ros-robot-state-publisher rviz python3-tf2-msgs python3-trajectory-msgs \
                python3-std-msgs python3-sensor-msgs python3-visualization-msgs \
                python3-geometry-msgs python3-resource-retriever xvfb imagemagick
        else
            echo "note: apt offers no ros-core here (Debian 12 does): the ROS 1 tests will skip"
        fi
    fi
    if ! [ -x "$BIN/python" ]; then
        if ! "$python" -m venv "$VENV" >/dev/null 2>&1; then
            rm -rf "$VENV"
            apt_install python3-venv
            "$python" -m venv "$VENV"
        fi
    fi
    # The headset page: its JS from npm (package-lock.json) bundled by esbuild into the
    # package (hgcli/live/web/static, shipped in the wheel); Debian's chromium and
    # chromedriver run it headless in the tests and the benchmark.
    page=hgcli/live/web/page
    for pair in chromium:chromium chromedriver:chromium-driver node:nodejs npm:npm; do
        command -v "${pair%%:*}" >/dev/null 2>&1 || apt_install "${pair#*:}"
    done
    if ! [ -f hgcli/live/web/static/app.js ] || [ "$page/package-lock.json" -nt hgcli/live/web/static/app.js ] ||
        [ -n "$(find "$page/src" -newer hgcli/live/web/static/app.js)" ]; then
        (cd "$page" && npm ci --no-audit --no-fund --loglevel=error && npm run --silent build)
    fi
    stamp=$VENV/.installed
    if ! [ -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
        "$BIN/python" -m pip install -q "pip==$PIP_VERSION"
        "$BIN/python" -m pip install -q -c constraints.txt -e '.[dev]'
        touch "$stamp"
    fi
    # numba compiles the guidance kernels on first use (about a minute): pay it here, once;
    # when they are cached this is a cheap check.
    "$BIN/hgcli" warmup
}

checks() {
    bin=$1
    lint_paths=""
    for d in hgcli tests bench robots docs; do [ -d "$d" ] && lint_paths="$lint_paths $d"; done
    # shellcheck disable=SC2086
    "$bin/ruff" check $lint_paths
    "$bin/mypy"
    "$bin/python" -m pytest -q -n 2
}

# A throwaway venv with the newest versions pyproject.toml allows (no constraints).
fresh_venv() {
    dir=$1
    python=$(find_python) || { echo "error: hgcli needs Python 3.11 or newer" >&2; exit 1; }
    rm -rf "$dir"
    "$python" -m venv "$dir"
    "$dir/bin/python" -m pip install -q "pip==$PIP_VERSION"
    "$dir/bin/python" -m pip install -q --upgrade --upgrade-strategy eager -e '.[dev]'
}

job=${1:-}
case "$job" in
    setup)
        setup ;;
    demo)
        setup
        "$BIN/hgcli" demo ;;
    test)
        setup
        checks "$BIN" ;;
    lock)
        fresh_venv .venv-lock
        {
            echo "# Exact versions for 'sh dev.sh setup' (pip install -c). Regenerate with 'sh dev.sh lock'."
            .venv-lock/bin/python -m pip freeze --exclude-editable | grep -v '^#' | LC_ALL=C sort -f
        } > constraints.txt.tmp
        mv constraints.txt.tmp constraints.txt
        rm -rf .venv-lock
        echo "wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)" ;;
    latest)
        setup
        fresh_venv .venv-latest
        checks .venv-latest/bin ;;
    *)
        echo "usage: sh dev.sh setup|demo|test|lock|latest" >&2
        exit 2 ;;
esac
