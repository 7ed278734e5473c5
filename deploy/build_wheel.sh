#!/bin/sh
# Build the project's wheel (pure Python, with its models and camera files) with the
# locked build tools:
#
#   deploy/build_wheel.sh SOURCE BUILD_LOCK WHEEL_DIR
#
# The Dockerfile, deploy/arm64_smoke.sh and tests/packaging/test_packaging.py all build through
# this script. The build tools go into a throwaway environment, so that neither an old
# setuptools on the machine nor an unpinned download from build isolation shapes the
# wheel. PYTHON picks the interpreter (default python3).
set -eu

if [ "$#" -ne 3 ]; then
    echo "usage: deploy/build_wheel.sh SOURCE BUILD_LOCK WHEEL_DIR" >&2
    exit 2
fi
source=$1
lock=$2
out=$3
python=${PYTHON:-python3}
[ -f "$source/pyproject.toml" ] || { echo "deploy/build_wheel.sh: no pyproject.toml in $source" >&2; exit 2; }
[ -f "$lock" ] || { echo "deploy/build_wheel.sh: no such file: $lock" >&2; exit 2; }

tools=$(mktemp -d)
trap 'rm -rf "$tools"' EXIT
"$python" -m venv --without-pip "$tools/venv"
"$python" -m pip --python "$tools/venv/bin/python" install --quiet --require-hashes --no-deps --only-binary=:all: -r "$lock"
# setuptools stages the wheel in SOURCE/build/bdist.*: a build killed there leaves it behind,
# and the next one stops on "File exists". Nothing else lives in that scratch folder.
rm -rf "$source"/build/bdist.*
"$python" -m pip --python "$tools/venv/bin/python" wheel --quiet --no-deps --no-build-isolation --wheel-dir "$out" "$source"
