#!/usr/bin/env bash
# Run siwnet-infer as aarch64 code (emulated by qemu-user) and compare with x86-64:
#
#   deploy/arm64_smoke.sh [FRAMES_DIR [CALIBRATION [MODEL]]]     (or: make arm64-smoke)
#
# Defaults: the first 3 frames of examples/frames, examples/camera.yaml, the bundled
# model. Steps, all inside build/arm64-smoke/ (kept between runs; delete it to start over):
#  1. an arm64 Debian 12 userland with python3.11: debootstrap --foreign downloads it, and
#     its .debs are unpacked with dpkg -x, since the second stage cannot run on x86-64;
#  2. the aarch64 wheels of requirements/arm64-smoke.lock installed with pip --target,
#     and the project's own wheel (pure Python) beside them;
#  3. x86-64: the same project wheel in a virtual environment from requirements/deploy.lock
#     (deploy/install.sh, the image's install);
#  4. siwnet-infer on the frames on both, and every numeric column compared within 1e-4;
#  5. with ARM64_SMOKE_INT8=INT8_MODEL (an int8 model of MODEL's weights, e.g. the S8S8 one of
#     `make arm64-smoke-s8s8`): that model on both too, and its aarch64 results held to the
#     int8 export's drift limits (export/drift.py) against the aarch64 fp32 results: friction
#     within 0.01, lower and upper within 0.02 on every frame (with a few frames the largest
#     difference stands in for the 99th percentile). The x86-64 drift is printed beside it.
# It prints the installed size of both and exits 0 only when the results agree.
# Emulation takes about a minute per frame: a functional check, never a timing.
set -euo pipefail
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore

repo=$(cd "$(dirname "$0")/.." && pwd)
work=${ARM64_SMOKE_DIR:-$repo/build/arm64-smoke}
frames_in=${1:-$repo/examples/frames}
calibration=${2:-$repo/examples/camera.yaml}
model=${3:-}
int8_model=${ARM64_SMOKE_INT8:-}
frame_count=${ARM64_SMOKE_FRAMES:-3}
python=${PYTHON:-python3}
tolerance=1e-4
# The int8 export's drift limits (export/drift.py: FRICTION_P99_LIMIT, BOUND_P99_LIMIT).
friction_limit=0.01
bound_limit=0.02

say() { echo "arm64-smoke: $*" >&2; }
fail() { say "$*"; exit 2; }

[ -d "$frames_in" ] || fail "no frames folder $frames_in: give one as the first argument"
[ -f "$calibration" ] || fail "no calibration file $calibration: give one as the second argument"
[ -z "$model" ] || [ -f "$model" ] || fail "no model file $model"
[ -z "$int8_model" ] || [ -f "$int8_model" ] || fail "no int8 model file $int8_model (ARM64_SMOKE_INT8)"
if ! command -v debootstrap >/dev/null || ! command -v qemu-aarch64-static >/dev/null; then
    [ "$(id -u)" = 0 ] || fail "needs debootstrap and qemu-user-static: apt-get install debootstrap qemu-user-static"
    say "installing debootstrap and qemu-user-static"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap qemu-user-static >/dev/null
fi

mkdir -p "$work"
rootfs=$work/rootfs
if [ ! -x "$rootfs/usr/bin/python3.11" ]; then
    say "downloading an arm64 Debian 12 userland with python3.11 (debootstrap --foreign)"
    rm -rf "$rootfs"
    debootstrap --foreign --arch=arm64 --variant=minbase --include=python3.11 bookworm "$rootfs" \
        >"$work/debootstrap.log" 2>&1 || fail "debootstrap failed: see $work/debootstrap.log"
    for deb in "$rootfs"/var/cache/apt/archives/*.deb; do
        dpkg -x "$deb" "$rootfs"
    done
fi

# The project wheel, built once from this checkout, serves both architectures.
rm -rf "$work/wheel"
PYTHON=$python sh "$repo/deploy/build_wheel.sh" "$repo" "$repo/requirements/build.lock" "$work/wheel" \
    >"$work/build_wheel.log" 2>&1 || fail "building the project wheel failed: see $work/build_wheel.log"
wheel=$(ls "$work"/wheel/siwnet-*.whl)

say "installing the aarch64 wheels (requirements/arm64-smoke.lock) and the project"
rm -rf "$work/aarch64"
"$python" -m pip install --quiet --target "$work/aarch64/site" --require-hashes --no-deps --only-binary=:all: \
    --platform manylinux_2_28_aarch64 --platform manylinux_2_17_aarch64 --platform manylinux2014_aarch64 \
    --python-version 3.11 --implementation cp -r "$repo/requirements/arm64-smoke.lock"
"$python" -m pip install --quiet --target "$work/aarch64/app" --no-deps --no-index "$wheel"
# Only for its size: the image's own aarch64 set (requirements/deploy.lock), not run here.
rm -rf "$work/aarch64-deploy"
"$python" -m pip install --quiet --target "$work/aarch64-deploy" --require-hashes --no-deps --only-binary=:all: \
    --platform manylinux_2_28_aarch64 --platform manylinux_2_17_aarch64 --platform manylinux2014_aarch64 \
    --python-version 3.11 --implementation cp -r "$repo/requirements/deploy.lock"

say "installing the x86-64 deployment environment (deploy/install.sh, requirements/deploy.lock)"
rm -rf "$work/x86_64"
PYTHON=$python sh "$repo/deploy/install.sh" "$work/x86_64" "$repo/requirements/deploy.lock" "$wheel" >/dev/null

rm -rf "$work/frames" && mkdir -p "$work/frames"
mapfile -t picked < <(find "$frames_in" -maxdepth 1 -type f \( -iname '*.jpg' -o -iname '*.jpeg' -o -iname '*.png' \) | sort | head -n "$frame_count")
[ "${#picked[@]}" -gt 0 ] || fail "no .jpg/.jpeg/.png frames in $frames_in"
cp -- "${picked[@]}" "$work/frames/"
cp -- "$calibration" "$work/camera.yaml"
# No per-frame time limit: an emulated frame takes about a minute (the default limit is 10 s).
infer_args=(frames --calib camera.yaml --threads 2 --workers 1 --no-progress --frame-timeout 0)
[ -z "$model" ] || { cp -- "$model" "$work/model.onnx"; infer_args+=(--model model.onnx); }
rm -f "$work/int8.onnx" "$work"/*-int8.csv
[ -z "$int8_model" ] || cp -- "$int8_model" "$work/int8.onnx"

cd "$work"
say "x86-64 run on ${#picked[@]} frames"
"$work/x86_64/bin/siwnet-infer" "${infer_args[@]}" -o x86_64.csv
aarch64_infer() {
    env -i PATH=/usr/bin:/bin PYTHONNOUSERSITE=1 PYTHONPATH="$work/aarch64/app:$work/aarch64/site" \
        qemu-aarch64-static -L "$rootfs" "$rootfs/usr/bin/python3.11" -m siwnet.commands.infer "$@"
}
say "aarch64 run under qemu-aarch64-static (about a minute per frame)"
start=$(date +%s)
aarch64_infer "${infer_args[@]}" -o aarch64.csv
say "aarch64 run took $(( $(date +%s) - start )) s"
if [ -n "$int8_model" ]; then
    # A second --model after infer_args: the last one counts, so the int8 model replaces the fp32 one.
    say "int8 model $(basename -- "$int8_model"): x86-64 run, then aarch64 run"
    "$work/x86_64/bin/siwnet-infer" "${infer_args[@]}" --model int8.onnx -o x86_64-int8.csv
    start=$(date +%s)
    aarch64_infer "${infer_args[@]}" --model int8.onnx -o aarch64-int8.csv
    say "aarch64 int8 run took $(( $(date +%s) - start )) s"
fi

machine=$(env -i PYTHONNOUSERSITE=1 PYTHONPATH="$work/aarch64/app:$work/aarch64/site" \
    qemu-aarch64-static -L "$rootfs" "$rootfs/usr/bin/python3.11" -c \
    'import platform, onnxruntime; print(platform.machine(), "onnxruntime", onnxruntime.__version__)')
say "emulated interpreter: $machine"
megabytes() { du -smc "$@" | tail -1 | cut -f1; }
say "installed size of the deployment side (dependencies + project):" \
    "x86-64 $(megabytes "$work/x86_64/lib/python3.11/site-packages") MB (venv site-packages, deploy.lock);" \
    "aarch64 $(megabytes "$work/aarch64-deploy" "$work/aarch64/app") MB (--target folders, deploy.lock)," \
    "$(megabytes "$work/aarch64/site" "$work/aarch64/app") MB with the smoke lock's onnxruntime"

"$python" - x86_64.csv aarch64.csv "$tolerance" <<'EOF'
import csv, sys

x86, arm, tolerance = sys.argv[1], sys.argv[2], float(sys.argv[3])
columns = ("friction", "sigma", "lower", "upper", "grip")
rows = [list(csv.DictReader(open(path, newline=""))) for path in (x86, arm)]
if [r["image"] for r in rows[0]] != [r["image"] for r in rows[1]]:
    sys.exit(f"arm64-smoke: different rows: {x86} and {arm}")
worst = 0.0
for a, b in zip(*rows):
    if a["status"] != "ok" or b["status"] != "ok":
        sys.exit(f"arm64-smoke: {a['image']}: status {a['status']} (x86-64) / {b['status']} (aarch64): "
                 f"{a['error'] or b['error']}")
    for column in columns:
        worst = max(worst, abs(float(a[column]) - float(b[column])))
verdict = "agree" if worst <= tolerance else "DIFFER"
print(f"arm64-smoke: {len(rows[0])} frames, x86-64 and aarch64 results {verdict}: "
      f"largest difference {worst:.2e} over {', '.join(columns)} (tolerance {tolerance:g})")
sys.exit(0 if worst <= tolerance else 1)
EOF
[ -n "$int8_model" ] || exit 0
"$python" - aarch64.csv aarch64-int8.csv x86_64.csv x86_64-int8.csv "$friction_limit" "$bound_limit" <<'EOF'
import csv, sys

arm_fp32, arm_int8, x86_fp32, x86_int8 = sys.argv[1:5]
friction_limit, bound_limit = float(sys.argv[5]), float(sys.argv[6])


def drift(fp32_path, int8_path):
    """Largest |int8 - fp32| of friction and of the bounds over the frames (every row must be ok)."""
    fp32, int8 = (list(csv.DictReader(open(path, newline=""))) for path in (fp32_path, int8_path))
    if [r["image"] for r in fp32] != [r["image"] for r in int8]:
        sys.exit(f"arm64-smoke: different rows: {fp32_path} and {int8_path}")
    for row in int8:
        if row["status"] != "ok":
            sys.exit(f"arm64-smoke: {int8_path}: {row['image']}: status {row['status']}: {row['error']}")
    friction = max(abs(float(a["friction"]) - float(b["friction"])) for a, b in zip(fp32, int8))
    bounds = max(abs(float(a[c]) - float(b[c])) for a, b in zip(fp32, int8) for c in ("lower", "upper"))
    return len(int8), friction, bounds


_, x86_friction, x86_bounds = drift(x86_fp32, x86_int8)
print(f"arm64-smoke: x86-64 int8 drift from fp32 (informative: this CPU's kernels): "
      f"largest |friction diff| {x86_friction:.4f}, |bound diff| {x86_bounds:.4f}")
frames, friction, bounds = drift(arm_fp32, arm_int8)
ok = friction <= friction_limit and bounds <= bound_limit
print(f"arm64-smoke: {frames} frames, aarch64 int8 drift from fp32 {'within' if ok else 'BEYOND'} the limits: "
      f"largest |friction diff| {friction:.4f} (limit {friction_limit:g}), "
      f"|bound diff| {bounds:.4f} (limit {bound_limit:g})")
sys.exit(0 if ok else 1)
EOF
