# syntax=docker/dockerfile:1
# Tsuya's image: the service (`tsuya serve`, the default command) and every farm step
# (`tsuya render`, `tsuya assemble`, `openjd`), on Mesa's EGL (llvmpipe) by default. On a
# host with the NVIDIA container toolkit, run with `--gpus all`: glvnd picks NVIDIA's EGL
# vendor library, which the toolkit mounts when `graphics` is among the capabilities
# below. The renderer string in every manifest shows which one rendered.
#
#   docker build -t tsuya .
#   podman build --format docker -t tsuya .    # podman: keep the HEALTHCHECK (OCI has none)
#   docker run -p 8600:8600 -v tsuya-data:/data -e TSUYA_TOKENS=a-long-secret tsuya
#
# Bound to 0.0.0.0, the service requires bearer tokens (TSUYA_TOKENS) unless TSUYA_AUTH=off
# says otherwise. Reproducible: the Python dependencies are docker/requirements.lock
# (exact versions and hashes, `make lock`). The runtime stage is three layers over the
# base: the dependencies (rebuilt only when the lock changes), the sample jobs, and tsuya
# itself (a few MB: what a code change ships). docs/container.md has the measured sizes
# (docker/measure.sh builds the image and measures them).

FROM debian:bookworm-slim AS base
ENV DEBIAN_FRONTEND=noninteractive
# Python and Mesa's EGL stack, nothing recommended. Most of this layer is llvmpipe's
# libLLVM and what it links (libxml2 with ICU, libz3). Left out, as the slim base leaves
# out docs: the ICU libraries libxml2 does not link (it needs only libicuuc and its data)
# and X11's locale tables (input methods: nothing here opens a display). The stdlib's
# bytecode goes too: with PYTHONPYCACHEPREFIX set (runtime stage) Python never reads it.
# hadolint ignore=DL3008
RUN printf 'path-exclude %s\n' '/usr/lib/*/libicui18n.so*' '/usr/lib/*/libicuio.so*' \
      '/usr/lib/*/libicutest.so*' '/usr/lib/*/libicutu.so*' '/usr/share/X11/locale/*' \
      > /etc/dpkg/dpkg.cfg.d/tsuya-slim \
 && apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 ca-certificates \
      libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/* \
 && find /usr/lib/python3* -depth -type d -name __pycache__ -exec rm -rf {} +

FROM base AS build
# hadolint ignore=DL3008
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3-venv binutils \
 && rm -rf /var/lib/apt/lists/*
# pip has a venv of its own and installs into the image's venv with --python, so the
# image's venv never holds pip or setuptools.
RUN python3 -m venv /tmp/pip \
 && python3 -m venv --without-pip /opt/tsuya/venv
# The dependencies: their own layer, rebuilt only when the lock changes. No .pyc files
# (Python writes them under PYTHONPYCACHEPREFIX on first use), no test folders, no C and
# Cython sources or type stubs beside the built extensions, and the extension modules
# stripped of their symbol tables (25 MB; not the libraries auditwheel vendored into
# `*.libs/`, which strip would break). The .pth file puts tsuya's own folder (below) on
# the path.
COPY docker/requirements.lock docker/build-constraints.txt /tmp/
RUN /tmp/pip/bin/pip --python /opt/tsuya/venv/bin/python install -q --no-cache-dir \
      --no-compile --require-hashes -r /tmp/requirements.lock \
 && find /opt/tsuya/venv/lib -depth -type d \( -name tests -o -name __pycache__ \) -exec rm -rf {} + \
 && find /opt/tsuya/venv/lib -type f \( -name '*.c' -o -name '*.pyx' -o -name '*.pxd' -o -name '*.pyi' \) -delete \
 && find /opt/tsuya/venv/lib -type f \( -name '*.cpython-*.so' -o -name '*.abi3.so' \) \
      -not -path '*.libs/*' -exec strip --strip-unneeded {} + \
 && /opt/tsuya/venv/bin/python -c "import pathlib, sysconfig; \
      pathlib.Path(sysconfig.get_path('purelib'), 'tsuya-app.pth').write_text('/opt/tsuya/app\n')"
# The code: tsuya alone into /opt/tsuya/app (its dependencies are in), then the sample jobs
# and demo assets it writes.
WORKDIR /src
COPY pyproject.toml LICENSE ./
COPY docs/PYPI.md docs/PYPI.md
COPY service service
COPY shaders shaders
COPY jobs jobs
RUN PIP_CONSTRAINT=/tmp/build-constraints.txt /tmp/pip/bin/pip --python /opt/tsuya/venv/bin/python \
      install -q --no-cache-dir --no-compile --no-deps --target /opt/tsuya/app . \
 && /opt/tsuya/app/bin/tsuya demo --jobs /opt/tsuya/jobs

FROM base AS runtime
# HOME, and caches under /tmp (Mesa's shader cache, matplotlib's, Python's bytecode), so
# any uid the container runs as (--user) has them writable.
ENV NVIDIA_DRIVER_CAPABILITIES=graphics,compute,utility \
    NVIDIA_VISIBLE_DEVICES=all \
    PATH=/opt/tsuya/app/bin:/opt/tsuya/venv/bin:$PATH \
    HOME=/home/tsuya \
    XDG_CACHE_HOME=/tmp/tsuya-cache \
    MPLCONFIGDIR=/tmp/tsuya-cache/matplotlib \
    PYTHONPYCACHEPREFIX=/tmp/tsuya-cache/pycache \
    TSUYA_STORAGE=/data TSUYA_HOST=0.0.0.0 TSUYA_PORT=8600
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/tsuya tsuya \
 && mkdir -p /data /opt/tsuya/jobs/out \
 && chown tsuya:tsuya /data /opt/tsuya/jobs/out
# Three layers: the dependencies (cached while the lock is unchanged), the sample jobs
# and demo assets, tsuya itself.
COPY --from=build /opt/tsuya/venv /opt/tsuya/venv
COPY --from=build /opt/tsuya/jobs /opt/tsuya/jobs
COPY --from=build /opt/tsuya/app /opt/tsuya/app
USER 10001:10001
# `docker run tsuya render jobs/turntable.json` renders into /opt/tsuya/jobs/out.
WORKDIR /opt/tsuya
EXPOSE 8600
VOLUME /data
# Docker keeps it; podman and buildah keep it only with `--format docker` (the OCI image
# format has no health check): `podman healthcheck run CONTAINER` then runs it.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python3", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/readyz' % os.environ.get('TSUYA_PORT', '8600'), timeout=4)"]
ENTRYPOINT ["tsuya"]
CMD ["serve"]
