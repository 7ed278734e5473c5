#!/usr/bin/env bash
# Run a built image on a folder of frames the way
# `docker run --rm -v DATA:/data:ro IMAGE [COMMAND...]` does, on a machine where
# `podman run` cannot start containers (no usable cgroups or rlimits) but podman can
# still create and mount them:
#
#   deploy/image_run.sh IMAGE DATA_DIR [COMMAND...]     (as root; stdout and stderr are the command's)
#
# A container is created (never started) and its root mounted; in a private mount and
# PID namespace DATA_DIR is bound read-only at the image's working folder, with /proc,
# /sys (read-only) and a minimal /dev; the command then runs under chroot as the image's
# user, with exactly the image's environment and working folder. COMMAND replaces the
# image's CMD (the image has no ENTRYPOINT). The container is removed afterwards. Exit
# status: the command's, or 2 when the image cannot be run.
set -euo pipefail

say() { echo "image-run: $*" >&2; }
fail() { say "$*"; exit 2; }

[ "$#" -ge 2 ] || fail "usage: deploy/image_run.sh IMAGE DATA_DIR [COMMAND...]"
image=$1
data=$2
shift 2
[ "$(id -u)" = 0 ] || fail "needs root: podman mounts containers here as root only"
[ -d "$data" ] || fail "no such folder: $data"
data=$(cd "$data" && pwd)
python=${PYTHON:-python3}

config=$(podman image inspect --format '{{json .Config}}' "$image" 2>/dev/null) \
    || fail "no image $image: build it first (make image)"
# One field of the image's config, NUL-separated, read with json (never through the shell).
config_field() {
    "$python" -c '
import json, sys
config, field = json.loads(sys.argv[1]), sys.argv[2]
value = config.get(field) or {"User": "0:0", "WorkingDir": "/"}.get(field, [])
for item in [value] if isinstance(value, str) else value:
    sys.stdout.write(item + "\0")' "$config" "$1"
}
mapfile -d '' -t environment < <(config_field Env)
mapfile -d '' -t entrypoint < <(config_field Entrypoint)
mapfile -d '' -t default_command < <(config_field Cmd)
mapfile -d '' -t user < <(config_field User)
mapfile -d '' -t workdir < <(config_field WorkingDir)
[ "${#entrypoint[@]}" -eq 0 ] || fail "$image has an ENTRYPOINT (${entrypoint[*]}): this runner expects a CMD only"
[ "$#" -gt 0 ] || set -- "${default_command[@]}"
[ "$#" -gt 0 ] || fail "$image has no CMD: give a command"
[[ "${user[0]}" =~ ^[0-9]+:[0-9]+$ ]] || fail "$image's USER ${user[0]} is not numeric uid:gid"
[[ "${workdir[0]}" == /* ]] || fail "$image's working folder ${workdir[0]} is not absolute"

container=siwnet-image-run-$$
podman create --name "$container" "$image" >/dev/null || fail "podman create failed for $image"
cleanup() {
    podman umount "$container" >/dev/null 2>&1 || true
    podman rm --force "$container" >/dev/null 2>&1 || true
}
trap cleanup EXIT
root=$(podman mount "$container") || fail "podman mount failed for $container"

# As a runtime does: the mount point of the volume is created in the container's own layer.
mkdir -p -- "$root${workdir[0]}"

# Positional arguments only, so no path is ever parsed as shell code:
#   $1 root, $2 data folder, $3 working folder, $4 uid:gid, then ENV... -- COMMAND...
inside='
set -e
root=$1 data=$2 workdir=$3 user=$4
shift 4
mount --bind "$data" "$root$workdir"
mount -o remount,bind,ro "$root$workdir"
mount -t proc -o nosuid,nodev,noexec proc "$root/proc"
mount --rbind /sys "$root/sys"
mount -o remount,bind,ro "$root/sys"
mount -t tmpfs -o nosuid,mode=755 tmpfs "$root/dev"
for node in null zero full random urandom; do
    : > "$root/dev/$node"
    mount --bind "/dev/$node" "$root/dev/$node"
done
exec chroot --userspec="$user" "$root" /usr/bin/env -i "$@"
'
# The command runs from the working folder, found on the image PATH as a runtime finds it.
set +e
unshare --mount --pid --fork --propagation private /bin/sh -c "$inside" sh \
    "$root" "$data" "${workdir[0]}" "${user[0]}" "${environment[@]}" \
    /bin/sh -c 'cd "$0" && exec "$@"' "${workdir[0]}" "$@"
status=$?
set -e
exit "$status"
