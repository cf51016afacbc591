#!/usr/bin/env bash
# `make docker-check`: build docker/Dockerfile with buildah and run in the image what
# docker/compose.yaml runs -- flight-sim with six aircraft and `swarm-guidance serve` against
# them, in two containers of the image on 127.0.0.1 -- for a bounded time. It passes when the
# guided swarm reaches the first waypoint and serve has written its records.
#
# For a machine with no Docker engine and no registry: it needs root, buildah and debootstrap
# (apt-get install buildah debootstrap), and builds on a Debian bookworm base made here with
# debootstrap (python3, python3-venv, python3-pip). The base is kept in buildah's storage and the
# image's layers are cached, so a second run builds nothing that has not changed.
#
# Environment:
#   DOCKER_CHECK_PORT     UDP port of aircraft 1 (default 35760; aircraft i on PORT + 10 (i - 1)),
#                         away from the 5760 of a flight-sim or SITL that may run beside it:
#                         containers run with --isolation chroot share the host's network
#   DOCKER_CHECK_SECONDS  how long serve guides (default 80; the first waypoint takes about 55 s)
#   DOCKER_CHECK_REBASE   1: make the base again
#   DEBIAN_MIRROR         where debootstrap fetches from (default: the host's own Debian source)
#   DOCKER_CHECK_CA       CA bundle the build's RUN steps trust (default: the host's)
set -euo pipefail
cd "$(dirname "$0")/.."

BASE=localhost/swarm-guidance-base:bookworm
IMAGE=localhost/swarm-guidance:check
PORT=${DOCKER_CHECK_PORT:-35760}
SECONDS_GUIDED=${DOCKER_CHECK_SECONDS:-80}
CA_BUNDLE=${DOCKER_CHECK_CA:-/etc/ssl/certs/ca-certificates.crt}
OUT=runs/docker-check
COMPOSE=docker/compose.yaml
export BUILDAH_ISOLATION=chroot

say() { printf '[docker-check %4ds] %s\n' "$SECONDS" "$*"; }
fail() { printf 'docker-check: FAILED: %s\n' "$*" >&2; exit 1; }

[ "$(id -u)" = 0 ] || fail "needs root (debootstrap, and buildah's chroot isolation)"
command -v buildah >/dev/null || fail "no buildah: apt-get install buildah debootstrap"

containers=()
sim_pid=
rootfs=
cleanup() {
    [ -n "$sim_pid" ] && kill "$sim_pid" 2>/dev/null && wait "$sim_pid" 2>/dev/null
    for c in "${containers[@]}"; do buildah rm "$c" >/dev/null 2>&1 || true; done
    [ -n "$rootfs" ] && rm -rf --one-file-system "$rootfs"
    return 0
}
trap cleanup EXIT

# --- the base: Debian bookworm with Python 3.11, as python:3.11-slim has ----------------------
debian_mirror() {
    if [ -n "${DEBIAN_MIRROR:-}" ]; then echo "$DEBIAN_MIRROR"; return; fi
    cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources \
        2>/dev/null |
        awk '/^URIs:/ { print $2 } /^deb / { for (i = 2; i <= NF; i++) if ($i ~ /:\/\//) { print $i; break } }' |
        grep -E '/debian/?$' | head -n 1 || true
}

if [ "${DOCKER_CHECK_REBASE:-0}" = 1 ] || ! buildah inspect --type image "$BASE" >/dev/null 2>&1; then
    command -v debootstrap >/dev/null || fail "no debootstrap: apt-get install debootstrap"
    rootfs=$(mktemp -d /var/tmp/swarm-guidance-base.XXXXXX)
    mirror=$(debian_mirror)
    say "making the base $BASE: debootstrap bookworm ${mirror:+from $mirror}"
    timeout 1200 debootstrap --variant=minbase --include=python3,python3-venv,python3-pip \
        bookworm "$rootfs/root" ${mirror:+"$mirror"} > "$rootfs/debootstrap.log" 2>&1 ||
        { tail -n 20 "$rootfs/debootstrap.log"; fail "debootstrap"; }
    rm -rf "$rootfs"/root/var/cache/apt/archives/*.deb "$rootfs"/root/var/lib/apt/lists/*
    ctr=$(buildah from scratch)
    containers+=("$ctr")
    tar -C "$rootfs/root" -cf - . | tar -C "$(buildah mount "$ctr")" -xpf -
    buildah umount "$ctr" >/dev/null
    buildah config --env LANG=C.UTF-8 --cmd '["python3"]' "$ctr"
    buildah commit --rm -q "$ctr" "$BASE" >/dev/null
    containers=()
    rm -rf --one-file-system "$rootfs"
    rootfs=
else
    say "base $BASE is there (DOCKER_CHECK_REBASE=1 to make it again)"
fi

# --- the image -----------------------------------------------------------------------------------
# The build's RUN steps see the host's CA bundle in place of the image's own, so pip trusts what
# the host trusts (a network that inspects TLS puts its CA there). It is mounted, not copied:
# none of it ends up in the image.
ca=()
[ -f "$CA_BUNDLE" ] && ca=(--volume "$CA_BUNDLE:/etc/ssl/certs/ca-certificates.crt:ro")
say "building $IMAGE from docker/Dockerfile on $BASE"
timeout 1800 buildah bud --isolation chroot --layers --quiet -f docker/Dockerfile \
    --build-arg BASE_IMAGE="$BASE" "${ca[@]}" -t "$IMAGE" . > /dev/null ||
    fail "buildah bud (run it without --quiet to see why: buildah bud --isolation chroot -f docker/Dockerfile --build-arg BASE_IMAGE=$BASE .)"

# --- what compose runs ---------------------------------------------------------------------------
# Service $1's `command:` list (or, with $2 = entrypoint, its `entrypoint: [...]`), one a line.
compose_list() {
    awk -v svc="$1" -v key="${2:-command}" '
        /^  [A-Za-z0-9_-]+:/ { here = ($1 == svc ":"); inlist = 0; next }
        here && $1 == key ":" {
            if (key == "entrypoint") { sub(/^[^[]*\[/, ""); sub(/\].*$/, ""); gsub(/[" ]/, "");
                                       n = split($0, a, ","); for (i = 1; i <= n; i++) print a[i] }
            else inlist = 1
            next }
        here && inlist && /^      - / { sub(/^      - /, ""); print; next }
        here && inlist { inlist = 0 }
    ' "$COMPOSE"
}
mapfile -t sim_entry < <(compose_list flight-sim entrypoint)
mapfile -t sim_args < <(compose_list flight-sim)
mapfile -t serve_args < <(compose_list guidance)
if [ "${#sim_entry[@]}" = 0 ] || [ "${#sim_args[@]}" = 0 ] || [ "${#serve_args[@]}" = 0 ]; then
    fail "could not read the flight-sim and guidance commands from $COMPOSE"
fi
mapfile -t entry < <(buildah inspect --type image \
    --format '{{range .OCIv1.Config.Entrypoint}}{{println .}}{{end}}' "$IMAGE" | sed '/^$/d')

count=
for a in "${sim_args[@]}"; do [[ $a =~ ^--count=([0-9]+)$ ]] && count=${BASH_REMATCH[1]}; done
[ -n "$count" ] || fail "$COMPOSE: flight-sim has no --count=N"
# The same aircraft on ports moved by PORT - 5760; every link must stay on loopback.
for i in "${!serve_args[@]}"; do
    a=${serve_args[$i]}
    if [[ $a =~ ^--connect=udpout:127\.0\.0\.1:([0-9]+)$ ]]; then
        serve_args[i]="--connect=udpout:127.0.0.1:$((BASH_REMATCH[1] - 5760 + PORT))"
    elif [[ $a == --connect* ]]; then
        fail "$COMPOSE: $a is not a udpout link on 127.0.0.1"
    fi
done

rm -rf "$OUT"
mkdir -p "$OUT"
sim=$(buildah from --pull=never "$IMAGE"); containers+=("$sim")
guide=$(buildah from --pull=never "$IMAGE"); containers+=("$guide")
# compose mounts ../runs on /app/runs: the folder must belong to the image's user
chown "$(timeout 60 buildah run "$guide" -- id -u):$(timeout 60 buildah run "$guide" -- id -g)" "$OUT"

say "flight-sim (${sim_entry[*]} ${sim_args[*]}) on udp 127.0.0.1:$PORT.."
# Bounded three ways: its own --duration, the timeout, and the kill once serve is done.
timeout $((SECONDS_GUIDED + 180)) buildah run "$sim" -- "${sim_entry[@]}" "${sim_args[@]}" \
    --base-port="$PORT" --duration=$((SECONDS_GUIDED + 120)) --quiet \
    < /dev/null > "$OUT/flight-sim.log" 2>&1 &
sim_pid=$!

say "serve for ${SECONDS_GUIDED} s (${entry[*]} ${serve_args[*]}), no terminal"
rc=0
timeout $((SECONDS_GUIDED + 120)) buildah run -v "$PWD/$OUT:/app/runs" "$guide" -- \
    "${entry[@]}" "${serve_args[@]}" --duration="$SECONDS_GUIDED" \
    < /dev/null > "$OUT/serve.log" 2>&1 || rc=$?
kill "$sim_pid" 2>/dev/null || true
wait "$sim_pid" 2>/dev/null || true
sim_pid=
if [ "$rc" != 0 ]; then
    tail -n 30 "$OUT/serve.log"
    echo "--- flight-sim:"; tail -n 10 "$OUT/flight-sim.log"
    fail "serve exited with status $rc ($OUT/serve.log)"
fi
grep -E "^compiling|^ *waypoints:|^ *minimum pair|^released" "$OUT/serve.log" | sed 's/^ */  /' || true

# --- the records, read in the image (it has numpy) -----------------------------------------------
out_dir=$(printf '%s\n' "${serve_args[@]}" | sed -n 's/^--out=//p')
out_dir=${out_dir#runs/}
[ -n "$out_dir" ] || fail "$COMPOSE: guidance has no --out=runs/..."
say "records in $OUT/$out_dir"
timeout 120 buildah run -v "$PWD/$OUT:/app/runs" "$guide" -- python3 - "runs/$out_dir" "$count" <<'EOF' ||
import json, math, os, sys
import numpy as np

out, count = sys.argv[1], int(sys.argv[2])
problems = []
for name in ("criteria.json", "trajectory.npz", "service.tlog", "events.jsonl"):
    path = os.path.join(out, name)
    if not os.path.isfile(path) or os.path.getsize(path) == 0:
        problems.append(f"{name} missing or empty")
if not problems:
    crit = json.load(open(os.path.join(out, "criteria.json")))
    t1 = crit["waypoint_times"][0] if crit["waypoint_times"] else None
    if t1 is None or not math.isfinite(t1):
        problems.append("the first waypoint was not reached")
    n = np.load(os.path.join(out, "trajectory.npz"))["R"].shape[1]
    if n != count:
        problems.append(f"trajectory.npz has {n} agents, not {count}")
    events = [json.loads(line) for line in open(os.path.join(out, "events.jsonl"))]
    taken = sorted({e["system_id"] for e in events if e["kind"] == "taken"})
    if len(taken) != count:
        problems.append(f"serve took vehicles {taken}, not all {count}")
    when = f"{t1:.1f} s" if t1 is not None and math.isfinite(t1) else "not reached"
    print(f"  first waypoint: {when}; {n} agents; vehicles taken {taken}; {len(events)} events")
for var in ("NUMBA_CACHE_DIR", "MPLCONFIGDIR"):
    if not os.access(os.environ.get(var, "/nonexistent"), os.W_OK):
        problems.append(f"{var} is not writable by uid {os.getuid()}")
for p in problems:
    print(f"  problem: {p}")
sys.exit(1 if problems else 0)
EOF
    fail "the records of the guided run"

# The image runs as any user id (compose `user:`, docker run --user): serve starts with no home.
timeout 120 buildah run --user 4242:4242 "$guide" -- "${entry[@]}" serve --connect="udpout:127.0.0.1:$PORT" \
    --mission=scenarios/missions/thesis-2d.plan --informed=1 --duration=0 --quiet \
    < /dev/null > "$OUT/serve-any-uid.log" 2>&1 ||
    { tail -n 5 "$OUT/serve-any-uid.log"; fail "serve as uid 4242"; }

say "passed: $count aircraft guided past the first waypoint in $IMAGE; records in $OUT/$out_dir"
