#!/usr/bin/env bash
# Build the image with podman and measure what docs/container.md reports: the image's
# size and its layers, the layers a one-line code change ships, the health check in both
# image formats, a sample job rendered and assembled inside, the service's health check,
# and what a mounted folder the image's user cannot write gives. Run as root on Debian 12:
#
#   apt-get install podman runc debootstrap    # once (not part of make setup or CI)
#   bash docker/measure.sh                      # about 5 minutes; prints a Markdown report
#
# The base image is a local debian:bookworm-slim (docker/base-image.sh) where it is not
# there already, so no registry is needed. Where the host reaches PyPI through a
# TLS-inspecting proxy, the host's CA bundle (BUILD_CA, default $PIP_CERT) is lent to the
# build's RUN steps (never copied into the image). RUN_FLAGS are passed to every `podman
# run`: the default lowers the open-file and process limits, which sandboxes that refuse
# to raise them (runc: "error setting rlimit") need.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
TAG=${TAG:-localhost/tsuya:measure}
BUILD_CA=${BUILD_CA:-${PIP_CERT:-}}
read -r -a RUN_FLAGS <<< "${RUN_FLAGS:---ulimit nofile=4096:4096 --ulimit nproc=4096:4096}"
WORK=$(mktemp -d /tmp/tsuya-measure.XXXXXX)
trap 'podman rm -f tsuya-measure-serve >/dev/null 2>&1 || true; rm -rf "$WORK"' EXIT
for tool in podman runc; do
  command -v $tool >/dev/null || { echo "measure: needs $tool (apt-get install $tool)" >&2; exit 2; }
done
bash "$REPO/docker/base-image.sh" >&2

BUILD=(podman build --format docker)
if [ -n "$BUILD_CA" ]; then
  printf '[global]\ncert = /run/tsuya-build-ca.crt\n' > "$WORK/pip.conf"
  BUILD+=(-v "$WORK/pip.conf:/etc/pip.conf:ro" -v "$BUILD_CA:/run/tsuya-build-ca.crt:ro")
fi
run() { podman run --rm "${RUN_FLAGS[@]}" "$@" 2> >(grep -v 'level=error' >&2); }
mb() { awk '{printf "%.1f MB", $1 / 1e6}'; }
layers() { # one line a layer, newest first: size in MB, then the instruction
  podman history --no-trunc --format '{{.Size}}|{{.CreatedBy}}' "$1" \
    | awk -F'|' '$1 != "0B" && $1 != "0 B" {sub(/^\/bin\/sh -c (#\(nop\) )?/, "", $2); printf "| %s | `%s` |\n", $1, substr($2, 1, 70)}'
}
layer_ids() { podman image inspect --format '{{range .RootFS.Layers}}{{println .}}{{end}}' "$1" | sed '/^$/d'; }

# --- build from a copy of the checkout (what git tracks, and untracked files it does not ignore)
mkdir -p "$WORK/ctx"
(cd "$REPO" && git ls-files -co --exclude-standard -z | xargs -0 tar -c --no-recursion 2>/dev/null) | tar -x -C "$WORK/ctx"
t0=$(date +%s)
"${BUILD[@]}" -q -t "$TAG" "$WORK/ctx" >/dev/null
t1=$(date +%s)

echo "## Image measured by docker/measure.sh"
echo
echo "$(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, $(podman --version), $(runc --version | head -1), base $(podman image inspect --format '{{.Size}}' docker.io/library/debian:bookworm-slim | mb) (local debootstrap)"
echo
echo "- image: **$(podman image inspect --format '{{.Size}}' "$TAG" | mb)** (built in $((t1 - t0)) s)"
echo
echo "| layer | instruction |"
echo "|---|---|"
layers "$TAG"

# --- a one-line code change: which layers change, and how big they are
echo "# a one-line change" >> "$WORK/ctx/service/tsuya/__init__.py"
t0=$(date +%s)
"${BUILD[@]}" -q -t "$TAG-change" "$WORK/ctx" >/dev/null
t1=$(date +%s)
mapfile -t before < <(layer_ids "$TAG")
mapfile -t after < <(layer_ids "$TAG-change")
changed=()
for i in "${!after[@]}"; do [ "${after[$i]}" = "${before[$i]:-}" ] || changed+=("$i"); done
echo
echo "- after a one-line change to service/tsuya/__init__.py (rebuilt in $((t1 - t0)) s): ${#changed[@]} of ${#after[@]} layers changed:"
mapfile -t sizes < <(podman history --format '{{.Size}}|{{.CreatedBy}}' "$TAG-change" | awk -F'|' '$1 != "0B" && $1 != "0 B"' | tac)
for i in "${changed[@]}"; do
  echo "  - layer $((i + 1)) of ${#after[@]}: ${sizes[$i]%%|*} (\`$(echo "${sizes[$i]#*|}" | sed -E 's/^\/bin\/sh -c (#\(nop\) )?//' | cut -c1-60)\`)"
done
podman rmi "$TAG-change" >/dev/null

# --- the health check in each format
hc=$(podman image inspect --format '{{json .HealthCheck}}' "$TAG")
echo "- HEALTHCHECK with --format docker: \`$(echo "$hc" | cut -c1-90)...\`"
OCI=("${BUILD[@]}"); OCI[3]=oci
"${OCI[@]}" -q -t "$TAG-oci" "$WORK/ctx" > "$WORK/oci.log" 2>&1 || true
echo "- HEALTHCHECK with --format oci: \`$(podman image inspect --format '{{json .HealthCheck}}' "$TAG-oci")\`$(grep -o 'HEALTHCHECK is not supported for OCI image format[^"]*' "$WORK/oci.log" | head -1 | sed 's/^/ (podman: "/;s/$/")/')"
podman rmi "$TAG-oci" >/dev/null 2>&1 || true

# --- a sample job rendered and assembled in the image, as uid 10001
log="$WORK/render.log"
run "$TAG" render jobs/avatar_turntable.json --frames 1-2 > "$log" 2>&1
run --entrypoint sh "$TAG" -c 'tsuya render jobs/turntable.json --frames 1-3 && tsuya assemble jobs/turntable.json --pictures-only' >> "$log" 2>&1
echo "- rendered in the image: \`$(grep -m1 'frames in' "$log")\`; then \`assemble\`; warnings or errors on stderr: $(grep -ciE 'warn|fail|cannot|error' "$log" || true)"
echo "- sample jobs in the image: \`$(run --entrypoint sh "$TAG" -c 'cd jobs && ls *.json openjd keys | tr "\n" " "')\`"

# --- every extension module still imports (they are stripped), and the pick's ray cast runs
check=$(run --entrypoint python3 "$TAG" -c '
import importlib, pathlib, sys, sysconfig
import numpy as np, trimesh
import psycopg, scipy.linalg  # what imports their extensions first (their own order)
root = pathlib.Path(sysconfig.get_path("purelib")); n = bad = 0
for p in sorted(root.rglob("*.so")):
    rel = p.relative_to(root)
    # vendored libraries; Tk is not installed; the scipy sqrtm kernel imports only from the
    # module that wraps it (it fails the same way unstripped)
    if rel.parts[0].endswith(".libs") or "tk" in p.name or "sqrtm_triu" in p.name:
        continue
    n += 1
    try:
        importlib.import_module(".".join(rel.parts[:-1] + (rel.name.split(".")[0],)))
    except ImportError as e:
        bad += 1; print("failed:", rel, e)
hit = trimesh.creation.icosphere().ray.intersects_first([[0, 0, 5]], [[0, 0, -1]])
print(f"{n - bad} of {n} extension modules import; the ray cast of a pick hits face {hit[0]}")' | tail -1)
echo "- in the image: $check"

# --- the service and its health check
podman run -d --name tsuya-measure-serve "${RUN_FLAGS[@]}" -e TSUYA_AUTH=off "$TAG" > /dev/null 2>&1
ok=no
for _ in $(seq 60); do
  if podman healthcheck run tsuya-measure-serve >/dev/null 2>&1; then ok=yes; break; fi
  sleep 1
done
echo "- \`podman healthcheck run\` on \`tsuya serve\`: healthy: $ok"
podman rm -f tsuya-measure-serve >/dev/null 2>&1

# --- a mounted folder uid 10001 cannot write, then the same with --user
mkdir -m 755 "$WORK/shots" && chown 4242:4242 "$WORK/shots"
msg=$(run -v "$WORK/shots:/shots" "$TAG" render jobs/turntable.json --frames 1 --out /shots/tt 2>&1 || true)
echo "- render into a host folder owned by uid 4242: \`$(echo "$msg" | grep 'tsuya: error' | head -1)\`"
run --user 4242:4242 -v "$WORK/shots:/shots" "$TAG" render jobs/turntable.json --frames 1 --out /shots/tt --quiet > /dev/null 2>&1 \
  && echo "- the same with \`--user 4242:4242\`: rendered ($(ls "$WORK/shots/tt" | tr '\n' ' '))"
