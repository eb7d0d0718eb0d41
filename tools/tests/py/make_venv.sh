#!/usr/bin/env bash
# Makes the virtual environment VENV of the independent Python tools the tests compare with
# (requirements.txt beside this script), or finds it ready: a VENV whose marker holds the same
# requirements is left as it is, so the script can run ahead of the tests (scripts/test.sh
# runs it beside the build) and again from them. Exits non-zero, saying why, when Python,
# venv or the package index is not available.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$1"
req="$here/requirements.txt"
if [ -x "$venv/bin/python" ] && cmp -s "$req" "$venv/requirements.installed"; then
    exit 0
fi
rm -f "$venv/requirements.installed"
python3 -m venv --clear "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
cp "$req" "$venv/requirements.installed"
