# Tsuya's image: the CLI on Mesa's EGL (llvmpipe) by default. On a host with the NVIDIA
# container toolkit, run with `--gpus all`: glvnd picks NVIDIA's EGL vendor library, which
# the toolkit mounts when `graphics` is among the driver capabilities below. The renderer
# string in every manifest shows which one rendered.
FROM debian:bookworm-slim
ENV DEBIAN_FRONTEND=noninteractive \
    NVIDIA_DRIVER_CAPABILITIES=graphics,compute,utility \
    NVIDIA_VISIBLE_DEVICES=all
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 python3-venv ca-certificates \
      libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 libglvnd0 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/tsuya
COPY pyproject.toml README.md ./
COPY service service
COPY shaders shaders
COPY jobs jobs
# Runtime only: the renderer and the service (`make setup` adds the test, farm and bench
# tools, and the system packages they need, for development machines and CI).
RUN python3 -m venv .venv \
 && .venv/bin/pip install -q --no-cache-dir ".[service]" \
 && .venv/bin/tsuya demo --out jobs/assets
ENV PATH=/opt/tsuya/.venv/bin:$PATH
ENTRYPOINT ["tsuya"]
# The service: API plus embedded workers; assets, jobs and the job table in /data.
ENV TSUYA_STORAGE=/data TSUYA_HOST=0.0.0.0 TSUYA_PORT=8600
EXPOSE 8600
VOLUME /data
CMD ["serve"]
