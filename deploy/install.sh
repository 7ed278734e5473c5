#!/bin/sh
# Install the deployment side into a new virtual environment, exactly from a lock:
#
#   deploy/install.sh VENV LOCK SIWNET_WHEEL
#
# The Dockerfile and tests/packaging/test_packaging.py both install through this script, so the
# install that the tests run is the image's install. The environment gets the locked
# wheels (hash-checked, no dependency resolution), the project's wheel, and nothing
# else: no pip or setuptools, since pip runs from the interpreter that creates it.
# PYTHON picks that interpreter (default python3); PIP_NO_CACHE_DIR=1 keeps pip's
# cache out of an image layer.
set -eu

if [ "$#" -ne 3 ]; then
    echo "usage: deploy/install.sh VENV LOCK SIWNET_WHEEL" >&2
    exit 2
fi
venv=$1
lock=$2
wheel=$3
# The interpreter is found once, before the environment exists: were VENV/bin on PATH, a
# later lookup of python3 would find the environment's own interpreter, which has no pip.
python=$(command -v "${PYTHON:-python3}") || {
    echo "deploy/install.sh: no interpreter ${PYTHON:-python3}: set PYTHON to a Python 3 with pip" >&2
    exit 2
}
for file in "$lock" "$wheel"; do
    if [ ! -f "$file" ]; then
        echo "deploy/install.sh: no such file: $file" >&2
        exit 2
    fi
done
if [ -e "$venv" ]; then
    echo "deploy/install.sh: $venv already exists: give a new folder for the environment" >&2
    exit 2
fi

"$python" -m venv --without-pip "$venv"
# pip 22.3 and later can install into another interpreter's environment (--python).
"$python" -m pip --python "$venv/bin/python" install --require-hashes --no-deps --only-binary=:all: -r "$lock"
"$python" -m pip --python "$venv/bin/python" install --no-deps --no-index "$wheel"
"$python" -m pip --python "$venv/bin/python" check
