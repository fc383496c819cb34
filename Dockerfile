# syntax=docker/dockerfile:1
# Tsuya's image: the service (`tsuya serve`, the default command) and every farm step
# (`tsuya render`, `tsuya assemble`, `openjd`), on Mesa's EGL (llvmpipe) by default. On a
# host with the NVIDIA container toolkit, run with `--gpus all`: glvnd picks NVIDIA's EGL
# vendor library, which the toolkit mounts when `graphics` is among the capabilities
# below. The renderer string in every manifest shows which one rendered.
#
#   docker build -t tsuya .
#   docker run -p 8600:8600 -v tsuya-data:/data -e TSUYA_TOKENS=a-long-secret tsuya
#
# Bound to 0.0.0.0, the service requires bearer tokens (TSUYA_TOKENS) unless TSUYA_AUTH=off
# says otherwise. Reproducible: the Python dependencies are docker/requirements.lock
# (exact versions and hashes, `make lock`), installed in a layer of their own, so a code
# change reinstalls only tsuya itself. Only the runtime venv reaches the final stage.

FROM debian:bookworm-slim AS base
ENV DEBIAN_FRONTEND=noninteractive
# hadolint ignore=DL3008
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 ca-certificates \
      libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglvnd0 \
 && rm -rf /var/lib/apt/lists/*

FROM base AS build
# hadolint ignore=DL3008
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3-venv \
 && rm -rf /var/lib/apt/lists/*
# The dependencies: their own layer, rebuilt only when the lock changes. No .pyc files
# (they would be a sixth of the image; Python writes them under PYTHONPYCACHEPREFIX in
# /tmp on first use), no test folders, no C and Cython sources shipped beside the built
# extensions (fontTools and scipy: ~9 MB).
COPY docker/requirements.lock docker/build-constraints.txt /tmp/
RUN python3 -m venv /opt/tsuya/venv \
 && /opt/tsuya/venv/bin/pip install --no-cache-dir --no-compile --require-hashes -r /tmp/requirements.lock \
 && find /opt/tsuya/venv/lib -depth -type d \( -name tests -o -name __pycache__ \) -exec rm -rf {} + \
 && find /opt/tsuya/venv/lib -type f \( -name '*.c' -o -name '*.pyx' -o -name '*.pxd' \) -delete
# The code: tsuya alone (its dependencies are in), then the sample jobs and demo assets;
# pip and setuptools leave the venv.
WORKDIR /src
COPY pyproject.toml LICENSE ./
COPY docs/PYPI.md docs/PYPI.md
COPY service service
COPY shaders shaders
COPY jobs/__init__.py jobs/turntable.json jobs/light_sweep.json jobs/
COPY jobs/keys jobs/keys
COPY jobs/openjd jobs/openjd
RUN PIP_CONSTRAINT=/tmp/build-constraints.txt \
    /opt/tsuya/venv/bin/pip install --no-cache-dir --no-compile --no-deps . \
 && /opt/tsuya/venv/bin/tsuya demo --jobs /opt/tsuya/jobs \
 && /opt/tsuya/venv/bin/python -m pip uninstall -q -y pip setuptools

FROM base AS runtime
ENV NVIDIA_DRIVER_CAPABILITIES=graphics,compute,utility \
    NVIDIA_VISIBLE_DEVICES=all \
    PATH=/opt/tsuya/venv/bin:$PATH \
    PYTHONPYCACHEPREFIX=/tmp/tsuya-pycache \
    TSUYA_STORAGE=/data TSUYA_HOST=0.0.0.0 TSUYA_PORT=8600
COPY --from=build /opt/tsuya /opt/tsuya
RUN useradd --system --uid 10001 --user-group --home-dir /opt/tsuya --no-create-home tsuya \
 && mkdir -p /data /opt/tsuya/jobs/out \
 && chown tsuya:tsuya /data /opt/tsuya/jobs/out
USER 10001:10001
# `docker run tsuya render jobs/turntable.json` renders into /opt/tsuya/jobs/out.
WORKDIR /opt/tsuya
EXPOSE 8600
VOLUME /data
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python3", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/readyz' % os.environ.get('TSUYA_PORT', '8600'), timeout=4)"]
ENTRYPOINT ["tsuya"]
CMD ["serve"]
