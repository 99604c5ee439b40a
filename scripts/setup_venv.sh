#!/usr/bin/env bash
# Create or refresh .venv: CPython 3.12, the pinned ROS 2 Jazzy wheels, vsa_interfaces built into
# the venv, and vsa_ros installed. Idempotent: each step reruns only when its inputs changed.
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)
cd "$top"
venv="$top/.venv"

find_python312() {
    local candidate prefix
    if command -v pyenv >/dev/null 2>&1; then
        for version in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.[0-9]+)?$' | sort -V -r); do
            prefix=$(pyenv prefix "$version" 2>/dev/null) || continue
            if "$prefix/bin/python3.12" -c 'import venv' >/dev/null 2>&1; then
                echo "$prefix/bin/python3.12"
                return 0
            fi
        done
    fi
    for candidate in python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12 python3; do
        if "$candidate" -c 'import sys, venv; sys.exit(sys.version_info[:2] != (3, 12))' \
                >/dev/null 2>&1; then
            command -v "$candidate"
            return 0
        fi
    done
    echo 'error: CPython 3.12 not found (the ROS 2 Jazzy wheels are cp312);' \
         'install it with pyenv (pyenv install 3.12) or apt (python3.12-venv).' >&2
    return 1
}

newer_than_stamp() {  # true if the stamp is missing or any given file is newer
    local stamp=$1; shift
    [ -f "$stamp" ] || return 0
    [ -n "$(find "$@" -newer "$stamp" -print -quit 2>/dev/null)" ]
}

if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))'; then
    python=$(find_python312)
    echo "setup: creating .venv with $python"
    rm -rf "$venv"
    "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check -q)

if newer_than_stamp "$venv/.requirements-stamp" requirements.txt constraints.txt; then
    echo 'setup: installing pinned requirements (about 40 s on a fresh venv)'
    "${pip[@]}" install -r requirements.txt -c constraints.txt
    touch "$venv/.requirements-stamp"
fi

if newer_than_stamp "$venv/.interfaces-stamp" vsa_interfaces "$venv/.requirements-stamp"; then
    echo 'setup: building vsa_interfaces into .venv'
    "${pip[@]}" install --no-build-isolation --no-deps \
        --config-settings=cmake.define.VSA_PIP_PREFIX="$venv" ./vsa_interfaces
    touch "$venv/.interfaces-stamp"
fi

# vsa_ros itself: a regular (not editable) install, because editable installs skip data_files
# (ament index marker, package.xml, config). A few seconds, so always refreshed.
"${pip[@]}" install --no-build-isolation --no-deps --force-reinstall . >/dev/null
rm -rf build vsa_ros.egg-info
# Compile LWPR's numba kernels into their cache now (45-75 s when they changed, else about a
# second), so that no node pauses to compile them at its start. numba writes the cache beside
# the installed module (site-packages/vsa_ros/core/__pycache__); where that is not writable it
# uses NUMBA_CACHE_DIR or the user's cache directory, which this also fills. numba (0.68) keys
# the cache on the source file's content, so an unchanged file keeps it across the reinstall.
(cd / && "$venv/bin/python" -c 'import vsa_ros.core.lwpr_kernels')
# The same beside the sources, which the tests import (pytest.ini: pythonpath = .); else both
# pytest workers would compile them at once during collection.
"$venv/bin/python" -c 'import vsa_ros.core.lwpr_kernels'
