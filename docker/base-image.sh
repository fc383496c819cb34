#!/usr/bin/env bash
# A local debian:bookworm-slim for building the image where no container registry can be
# reached: debootstrap's minbase, slimmed as the official slim image is (no docs, man
# pages, locales or apt lists; dpkg told to leave them out of later installs too), then
# imported into podman under the name the Dockerfile's FROM asks for, so `podman build`
# uses it instead of pulling. Run as root on Debian or Ubuntu:
#
#   bash docker/base-image.sh            # imports docker.io/library/debian:bookworm-slim
#
# Needs debootstrap and podman (apt-get install debootstrap podman runc). A base that is
# already there is kept (BASE_REBUILD=1 makes it anew).
set -euo pipefail
IMAGE=${BASE_IMAGE:-docker.io/library/debian:bookworm-slim}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
if [ -z "${BASE_REBUILD:-}" ] && podman image exists "$IMAGE"; then
  echo "base image $IMAGE is there (BASE_REBUILD=1 to make it anew)"
  exit 0
fi
for tool in debootstrap podman; do
  command -v $tool >/dev/null || { echo "base-image: needs $tool (apt-get install $tool)" >&2; exit 2; }
done
ROOT=$(mktemp -d /tmp/tsuya-bookworm.XXXXXX)
trap 'rm -rf "$ROOT"' EXIT
debootstrap --variant=minbase bookworm "$ROOT" "$MIRROR" >/dev/null
# What the official slim image leaves out, now and in every later apt-get install.
cat > "$ROOT/etc/dpkg/dpkg.cfg.d/docker-slim" <<'EOF'
path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/groff/*
path-exclude /usr/share/info/*
path-exclude /usr/share/linda/*
path-exclude /usr/share/lintian/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
path-exclude /usr/share/man/*
EOF
cat > "$ROOT/etc/apt/apt.conf.d/docker-clean" <<'EOF'
DPkg::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
APT::Update::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
Dir::Cache::pkgcache "";
Dir::Cache::srcpkgcache "";
EOF
echo 'Acquire::Languages "none";' > "$ROOT/etc/apt/apt.conf.d/docker-no-languages"
echo 'Acquire::GzipIndexes "true";' > "$ROOT/etc/apt/apt.conf.d/docker-gzip-indexes"
cat > "$ROOT/etc/apt/sources.list" <<EOF
deb $MIRROR bookworm main
deb $MIRROR bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
EOF
find "$ROOT/usr/share/doc" -mindepth 1 -not -name copyright -not -type d -delete
find "$ROOT/usr/share/doc" -mindepth 1 -type d -empty -delete
rm -rf "$ROOT"/usr/share/{man,info,groff,linda,lintian}/* "$ROOT"/var/lib/apt/lists/* \
       "$ROOT"/var/cache/apt/* "$ROOT"/var/log/* "$ROOT"/tmp/*
find "$ROOT/usr/share/locale" -mindepth 1 -maxdepth 1 -not -name locale.alias -exec rm -rf {} +
tar -C "$ROOT" --numeric-owner -c . | podman import -q --change 'CMD ["bash"]' - "$IMAGE" >/dev/null
echo "base image $IMAGE: $(podman image inspect "$IMAGE" --format '{{.Size}}' | awk '{printf "%.0f MB", $1/1e6}')"
