#!/usr/bin/env bash
# Prepare the Python environment for socioform's peer benchmark.
#
# Creates a venv at ${SOCIOFORM_PEERS_VENV:-$HOME/.cache/socioform/peers-venv}
# (only if it does not exist yet) and installs the pinned peer simulator into
# it. Safe to run repeatedly: when the pinned version is already present it
# does nothing but report that.
set -euo pipefail

JUPEDSIM_VERSION="1.4.2"
VENV="${SOCIOFORM_PEERS_VENV:-$HOME/.cache/socioform/peers-venv}"
PYTHON="${PYTHON:-python3}"

if [[ ! -x "$VENV/bin/python" ]]; then
    echo "setup.sh: creating Python venv at $VENV" >&2
    mkdir -p "$(dirname "$VENV")"
    "$PYTHON" -m venv "$VENV"
fi

installed="$("$VENV/bin/python" -c 'import jupedsim; print(jupedsim.__version__)' 2>/dev/null || true)"
if [[ "$installed" == "$JUPEDSIM_VERSION" ]]; then
    echo "setup.sh: jupedsim $installed already installed in $VENV" >&2
    exit 0
fi

echo "setup.sh: installing jupedsim==$JUPEDSIM_VERSION (and its dependencies, e.g. numpy, shapely) from PyPI into $VENV" >&2
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "jupedsim==$JUPEDSIM_VERSION"
"$VENV/bin/python" -c 'import jupedsim; print("setup.sh: jupedsim", jupedsim.__version__, "ready")' >&2
