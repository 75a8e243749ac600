#!/bin/sh
# Install mapof-service from a source tree into a fresh virtual environment.
#
# The one list of install steps, shared by the Dockerfile (build stage), by
# tests/test_dockerfile.py (which runs it in a fresh venv) and by the bare-metal Raspberry Pi
# install in docs/deployment.md.
#
# usage: docker-install.sh SOURCE_DIR VENV_DIR
#   PYTHON   interpreter that creates the venv (default: python3; needs >= 3.11)
#   PIP_*    pip's own environment settings apply (the Dockerfile sets PIP_NO_CACHE_DIR=1)
set -eu

if [ "$#" -ne 2 ]; then
    echo "usage: $0 SOURCE_DIR VENV_DIR" >&2
    exit 2
fi
source_dir=$1
venv_dir=$2

"${PYTHON:-python3}" -m venv "$venv_dir"
"$venv_dir/bin/python" -m pip install --quiet --disable-pip-version-check "$source_dir"
# Smoke check: the console script starts and every sub-command imports.
"$venv_dir/bin/mapof-service" --help >/dev/null
