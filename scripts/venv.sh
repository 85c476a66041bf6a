#!/usr/bin/env bash
# Creates or refreshes .venv at the repository root from uv.lock (the one lock of truth).
# Finds a Python 3.12 (LeRobot 0.6.1 needs >= 3.12) and installs uv if it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

find_python() {
    if [ -n "${HUBE_PYTHON:-}" ]; then echo "$HUBE_PYTHON"; return; fi
    local candidates=()
    if command -v pyenv >/dev/null 2>&1; then
        candidates+=( $(ls -d "$(pyenv root)"/versions/3.12.*/bin/python3.12 2>/dev/null | sort -V -r) )
    fi
    candidates+=( /usr/bin/python3.12 /usr/local/bin/python3.12 )
    if command -v python3.12 >/dev/null 2>&1; then candidates+=( "$(command -v python3.12)" ); fi
    for py in "${candidates[@]}"; do
        # pyenv shims may exist and still refuse to run without PYENV_VERSION: try each one for real.
        if [ -x "$py" ] && "$py" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
            echo "$py"; return
        fi
    done
    return 1
}

if ! PY=$(find_python); then
    cat >&2 <<'MSG'
error: no Python 3.12 found (LeRobot 0.6.1 needs Python >= 3.12; this project pins 3.12).
fix:   install one, e.g. `pyenv install 3.12` or `apt-get install python3.12 python3.12-venv`,
       or point HUBE_PYTHON at a python3.12 executable, then rerun this command.
MSG
    exit 1
fi

if ! command -v uv >/dev/null 2>&1; then
    echo "uv not found: installing it with pip (python3 -m pip install uv)" >&2
    python3 -m pip install --quiet uv || "$PY" -m pip install --quiet uv
    hash -r
fi
UV=$(command -v uv || echo "$(python3 -c 'import sysconfig; print(sysconfig.get_path("scripts"))')/uv")

export UV_PYTHON_DOWNLOADS=never  # uv cannot download a CPython here; use the one found above
"$UV" sync --frozen --extra dev --python "$PY" --quiet
