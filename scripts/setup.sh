#!/usr/bin/env bash
# Create .venv in the checkout and install hybrid-tio with its test extras.
# torch is pinned to 2.13.0: on the project machines that is a CPU build from local disk;
# any other torch request may download a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check "torch==2.13.0"
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test]"
