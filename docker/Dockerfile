# The console image: Python 3.11, the CPU builds of torch and open3d, `pip install .` (no dev tools, no
# ray) into a venv at /opt/manway owned by root, headless MuJoCo through EGL with Mesa, and
# `manway serve` as an unprivileged user. Build it from the repository root:
#
#   tools/docker_check.sh stages the CPU torch wheel into docker/wheels/ and builds, or by hand:
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=<your approved base> -t manway .
#
# BASE_IMAGE: any Debian bookworm (or Debian-like with apt and Python 3.11) image; Python 3.11
# and venv are installed from its apt sources when the base lacks them. docker/README.md says
# how to build one from Debian's packages where no registry is reachable.
ARG BASE_IMAGE=debian:bookworm-slim

FROM ${BASE_IMAGE} AS build
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN if ! python3 -c 'import sys, venv, ensurepip; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then \
        apt-get update && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
        && rm -rf /var/lib/apt/lists/*; fi \
    && python3 -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version'
# the CPU wheel of torch, staged by tools/docker_check.sh (PyPI's torch is the CUDA build: 19
# nvidia packages, 7.5 GB); without it the build stops here rather than pull the CUDA one
COPY docker/wheels/ /tmp/wheels/
COPY constraints.txt /tmp/constraints.txt
RUN ls /tmp/wheels/torch-*+cpu-*.whl >/dev/null 2>&1 \
        || { echo "docker/wheels/ has no CPU torch wheel: run tools/docker_check.sh or see docker/README.md" >&2; exit 1; } \
    && python3 -m venv /opt/manway \
    && /opt/manway/bin/pip install -q -c /tmp/constraints.txt pip \
    && /opt/manway/bin/pip install -q -c /tmp/constraints.txt /tmp/wheels/torch-*+cpu-*.whl
COPY pyproject.toml README.md LICENSE /src/
COPY manway /src/manway
COPY twin /src/twin
COPY server /src/server
COPY planning /src/planning
COPY perception /src/perception
COPY static /src/static
# open3d as PyPI's open3d-cpu build of the pinned version (the same module; open3d's own
# wheel carries 460 MB of CUDA kernels), then the other dependencies with constraints.txt and
# a regular (not editable) install: the code, the page, the policies and the pose network
# live in site-packages. Checks: torch without CUDA, no nvidia-* package, no CUDA open3d.
RUN O3D=$(sed -n 's/^open3d==//p' /tmp/constraints.txt) && test -n "$O3D" \
    && /opt/manway/bin/pip install -q -c /tmp/constraints.txt "open3d-cpu==$O3D" \
    && /opt/manway/bin/python -c "import tomllib; d = tomllib.load(open('/src/pyproject.toml', 'rb'))['project']['dependencies']; print(chr(10).join(x for x in d if not x.startswith('open3d')))" > /tmp/requirements.txt \
    && /opt/manway/bin/pip install -q -c /tmp/constraints.txt -r /tmp/requirements.txt \
    && /opt/manway/bin/pip install -q --no-deps /src \
    && /opt/manway/bin/python -c 'import torch, sys; sys.exit(torch.version.cuda is not None)' \
    && ! /opt/manway/bin/pip list 2>/dev/null | grep -qiE '^(nvidia-|open3d )'

FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update && apt-get install -y --no-install-recommends \
        libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri libgomp1 libusb-1.0-0 \
    && { python3 -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null \
         || apt-get install -y --no-install-recommends python3; } \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --no-log-init --uid 10001 --user-group --home-dir /home/manway --create-home --shell /usr/sbin/nologin manway \
    && install -d -o manway -g manway -m 0750 /data \
    && install -d -o manway -g manway -m 0700 /keys
# root owns the application (read-only to the console's user)
COPY --from=build /opt/manway /opt/manway
COPY docker/healthcheck.py /opt/manway/healthcheck.py
# every native library found (Mesa's EGL, OpenMP, libusb): the app imports
RUN PYTHONDONTWRITEBYTECODE=1 /opt/manway/bin/python -c 'import open3d, torch, mujoco, manway.server.api.main'
# listen on every interface inside the container; the run log on the data volume, its HMAC
# key on another one (whoever copies the log's volume does not get the key that signs it);
# caches in /tmp, so the container runs with a read-only root file system
ENV PATH=/opt/manway/bin:$PATH MUJOCO_GL=egl PYOPENGL_PLATFORM=egl \
    MANWAY_HOST=0.0.0.0 MANWAY_PORT=8000 MANWAY_STOP_PORT=8001 \
    MANWAY_DB_PATH=/data/manway_runs.sqlite3 MANWAY_LOG_KEY_FILE=/keys/manway_runs.key \
    HOME=/home/manway MPLCONFIGDIR=/tmp/matplotlib XDG_CACHE_HOME=/tmp/cache PYTHONDONTWRITEBYTECODE=1
USER manway:manway
WORKDIR /data
VOLUME ["/data", "/keys"]
# 8000: the console; 8001: the stop line (POST /estop, a process of its own: docs/stop-path.md)
EXPOSE 8000 8001
# absolute paths: it works whatever the working directory, and follows MANWAY_PORT
HEALTHCHECK --interval=10s --timeout=3s --start-period=120s --retries=3 \
    CMD ["/opt/manway/bin/python", "/opt/manway/healthcheck.py"]
STOPSIGNAL SIGTERM
CMD ["/opt/manway/bin/manway", "serve"]
