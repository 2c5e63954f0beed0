#!/usr/bin/env bash
# Creates .venv and installs hubopt (with the dev extra when asked) on a fresh Debian machine.
# Installs Debian's libusb-1.0-0 (open3d loads it at import) when it is missing and we are root.
set -euo pipefail
cd "$(dirname "$0")/.."
extra="${1:-}"

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
        echo "setup: installing Debian package libusb-1.0-0 (open3d needs it)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "setup: open3d needs the Debian library libusb-1.0-0; run: sudo apt-get update && sudo apt-get install -y libusb-1.0-0" >&2
        exit 1
    fi
fi

PY=""
for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
        PY="$cand"; break
    fi
done
if [ -z "$PY" ]; then
    echo "setup: hubopt needs Python >= 3.11 (python3.11 or python3); none was found" >&2
    exit 1
fi

if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=".venv/.hubopt-installed${extra:+-$extra}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    .venv/bin/python -m pip install -q --upgrade pip >/dev/null
    if [ -n "$extra" ]; then
        .venv/bin/python -m pip install -q -e ".[$extra]"
    else
        .venv/bin/python -m pip install -q -e .
    fi
    touch "$stamp"
fi
