# The console image: the same install as `make run` (`make setup`: a venv, pip, torch 2.13.0
# CPU, `pip install -e '.[dev]'`), headless MuJoCo through EGL with Mesa, then `manway serve`.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
        make libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
# listen on every interface inside the container; the run log on the data volume
ENV MUJOCO_GL=egl MANWAY_HOST=0.0.0.0 MANWAY_DB_PATH=/data/manway_runs.sqlite3
RUN make setup && mkdir -p /data
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
    CMD .venv/bin/python -c "import urllib.request, sys; r = urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2); sys.exit(0 if r.status == 200 else 1)"
# `make run` is `make setup` (done above) then exactly this:
CMD [".venv/bin/manway", "serve"]
