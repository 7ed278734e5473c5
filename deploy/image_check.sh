#!/usr/bin/env bash
# Build the Dockerfile here and check that the image gives the development install's rows:
#
#   deploy/image_check.sh     (or: make image; as root, on a Debian machine)
#
# No registry image can be pulled here, so the base is a stand-in for
# python:3.11-slim-bookworm made from Debian 12 packages. Steps, in work/image/ (kept
# between runs; the base is built once):
#  1. the stand-in base: mmdebstrap (python3, python3-venv, passwd, ca-certificates), a
#     hash-pinned pip new enough for `pip --python`, and this machine's CA bundle so that
#     pip inside the build reaches the package registry; imported as a podman image whose
#     tag is a hash of that recipe;
#  2. the Dockerfile built unchanged from scratch (podman build --isolation chroot
#     --layers=false) with --build-arg PYTHON_IMAGE=<the stand-in base>; the install takes
#     whatever requirements/deploy.lock pins;
#  3. the image run as `docker run -v FRAMES:/data:ro IMAGE` would (deploy/image_run.sh) on
#     a copy of examples/frames, with its own CMD, bundled model and camera, and the
#     development install's siwnet-infer (SIWNET_DEV_BIN, default .venv/bin) run on the
#     same copy: the two CSVs must be byte-identical (or equal in every value);
#  4. every console script in pyproject.toml run in the image as the command (`--help`).
# Exit 0 only when all of that holds; 1 when the rows differ, 2 when a step fails.
set -euo pipefail
export PIP_DISABLE_PIP_VERSION_CHECK=1

repo=$(cd "$(dirname "$0")/.." && pwd)
work=${IMAGE_CHECK_DIR:-$repo/work/image}
image=${IMAGE_CHECK_TAG:-localhost/siwnet-runtime:check}
dev_bin=${SIWNET_DEV_BIN:-$repo/.venv/bin}
python=${PYTHON:-python3}
ca_bundle=/etc/ssl/certs/ca-certificates.crt
# The stand-in base's pip (Debian 12's own pip 23.0 is too old for `pip --python`).
pip_pin="pip==24.0 --hash=sha256:ba0d021a166865d2265246961bec0152ff124de910c5cc39f1156ce3fa7c69dc"
pip_wheel=pip-24.0-py3-none-any.whl

say() { echo "image-check: $*" >&2; }
fail() { say "$*"; exit 2; }
elapsed() { echo "$(( $(date +%s) - $1 )) s"; }
started=$(date +%s)

[ "$(id -u)" = 0 ] || fail "needs root: podman builds here as root (--isolation chroot)"
[ -x "$dev_bin/siwnet-infer" ] || fail "no development install at $dev_bin: run make install-dev, or set SIWNET_DEV_BIN"
[ -f "$ca_bundle" ] || fail "no CA bundle at $ca_bundle: pip inside the build could not reach the package registry"
if ! command -v podman >/dev/null || ! command -v mmdebstrap >/dev/null; then
    say "installing podman and mmdebstrap"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq podman mmdebstrap >/dev/null \
        || fail "apt-get install podman mmdebstrap failed"
fi
mkdir -p "$work"

# --- 1. the stand-in base ------------------------------------------------------------------
# mmdebstrap runs in $work, so that the recipe (and the base's tag) names no folder of this machine.
mmdebstrap_args=(
    --variant=apt --include=python3,python3-venv,passwd,ca-certificates
    --customize-hook="copy-in pip/$pip_wheel /tmp"
    --customize-hook="chroot \"\$1\" python3 /tmp/$pip_wheel/pip install --quiet --no-index --no-cache-dir --break-system-packages --root-user-action=ignore /tmp/$pip_wheel"
    --customize-hook="rm -f \"\$1\"/tmp/$pip_wheel"
    --customize-hook="upload $ca_bundle $ca_bundle"
    bookworm
)
# As python:3.11-slim-bookworm: PATH, LANG and CMD; PIP_CERT because pip uses its own
# certificates otherwise.
import_changes=(
    --change "ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    --change "ENV LANG=C.UTF-8"
    --change "ENV PIP_CERT=$ca_bundle"
    --change 'CMD ["python3"]'
)
recipe=$( { printf '%s\n' "$pip_pin" "${mmdebstrap_args[@]}" "${import_changes[@]}"; cat "$ca_bundle"; } | sha256sum | cut -c1-12)
base=localhost/siwnet-standin-python:3.11-bookworm-$recipe
if podman image exists "$base"; then
    say "stand-in base $base (built before)"
else
    step=$(date +%s)
    rm -rf "$work/pip" && mkdir -p "$work/pip"
    printf '%s\n' "$pip_pin" > "$work/pip/requirements.txt"
    "$python" -m pip download --quiet --no-deps --only-binary=:all: --require-hashes \
        -r "$work/pip/requirements.txt" -d "$work/pip" >"$work/pip.log" 2>&1 \
        || fail "downloading $pip_wheel failed: see $work/pip.log"
    say "building the stand-in base with mmdebstrap (a few minutes; log in $work/mmdebstrap.log)"
    rm -f "$work/base.tar"
    (cd "$work" && mmdebstrap "${mmdebstrap_args[@]}" base.tar) >"$work/mmdebstrap.log" 2>&1 \
        || fail "mmdebstrap failed: see $work/mmdebstrap.log"
    podman import "${import_changes[@]}" "$work/base.tar" "$base" >"$work/import.log" 2>&1 \
        || fail "podman import failed: see $work/import.log"
    rm -f "$work/base.tar"
    say "stand-in base $base built in $(elapsed "$step")"
fi

# --- 2. the image ----------------------------------------------------------------------------
# --layers=false (no layer cache, nothing left behind but the image): buildah 1.28 mounts
# `RUN --mount=type=bind,from=STAGE` only when that stage was built in the same run; a stage
# taken from the layer cache leaves the mount empty.
step=$(date +%s)
previous=$(podman image inspect --format '{{.Id}}' "$image" 2>/dev/null || true)
revision=$(git -C "$repo" rev-parse HEAD 2>/dev/null || echo unknown)
say "building $image from the Dockerfile (log in $work/build.log)"
podman build --isolation chroot --layers=false --build-arg PYTHON_IMAGE="$base" \
    --build-arg REVISION="$revision" -t "$image" -f "$repo/Dockerfile" "$repo" >"$work/build.log" 2>&1 \
    || fail "podman build failed: $(grep -m1 -E 'No module named|^Error:|ERROR:' "$work/build.log" || tail -1 "$work/build.log") (see $work/build.log)"
current=$(podman image inspect --format '{{.Id}}' "$image")
if [ -n "$previous" ] && [ "$previous" != "$current" ]; then
    podman rmi "$previous" >/dev/null 2>&1 || true
fi
size=$(podman image inspect --format '{{.Size}}' "$image")
say "built $image in $(elapsed "$step"): $(( size / 1000000 )) MB"

# --- 3. its rows against the development install's -----------------------------------------------
# A copy with plain permissions: the image's user (uid 10001) must read every frame.
rm -rf "$work/frames"
cp -R -- "$repo/examples/frames" "$work/frames"
chmod -R u=rwX,go=rX "$work/frames"
step=$(date +%s)
"$repo/deploy/image_run.sh" "$image" "$work/frames" >"$work/image.csv" 2>"$work/image.err" \
    || fail "the image's siwnet-infer exited $?: $(tail -1 "$work/image.err") (see $work/image.err)"
say "image: $(grep -m1 '^siwnet-infer:' "$work/image.err" || tail -1 "$work/image.err") ($(elapsed "$step"))"
(cd "$work/frames" && "$dev_bin/siwnet-infer" .) >"$work/development.csv" 2>"$work/development.err" \
    || fail "the development install's siwnet-infer exited $?: $(tail -1 "$work/development.err")"

"$python" - "$work/image.csv" "$work/development.csv" <<'EOF' || exit 1
import csv, sys

image_path, development_path = sys.argv[1], sys.argv[2]
image, development = (open(path, "rb").read() for path in (image_path, development_path))
rows = list(csv.reader(image.decode(errors="surrogateescape").splitlines()))
if not rows[1:]:
    sys.exit(f"image-check: no rows in {image_path}")
if image == development:
    print(f"image-check: the image's {len(rows) - 1} rows are byte-identical to the development install's")
    sys.exit(0)
other = list(csv.reader(development.decode(errors="surrogateescape").splitlines()))
if len(rows) != len(other):
    sys.exit(f"image-check: {len(rows) - 1} rows from the image, {len(other) - 1} from the development install")


def equal(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        return float(a) == float(b)
    except ValueError:
        return False


for number, (got, want) in enumerate(zip(rows, other)):
    if len(got) != len(want):
        sys.exit(f"image-check: row {number}: image {got!r}, development install {want!r}")
    for name, a, b in zip(rows[0], got, want):
        if not equal(a, b):
            sys.exit(f"image-check: row {number} column {name}: image {a!r}, development install {b!r}")
print(f"image-check: the image's {len(rows) - 1} rows equal the development install's in every value "
      "(not byte for byte)")
EOF

# --- 4. every console script as the image's command --------------------------------------------
mapfile -t scripts < <("$python" -c 'import sys, tomllib; print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["scripts"]))' "$repo/pyproject.toml")
for script in "${scripts[@]}"; do
    "$repo/deploy/image_run.sh" "$image" "$work/frames" "$script" --help >"$work/help.out" 2>&1 \
        || fail "$script --help as the image's command exited non-zero: $(tail -1 "$work/help.out")"
    grep -q 'usage' "$work/help.out" || fail "$script --help as the image's command printed no usage"
done
say "every console script runs as the image's command: ${scripts[*]}"
say "passed in $(elapsed "$started")"
