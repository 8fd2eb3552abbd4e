# The console image: the same install as `make run` (pip into a venv), headless EGL.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
        make libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
ENV MUJOCO_GL=egl MANWAY_HOST=0.0.0.0
RUN make setup
EXPOSE 8000 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s \
    CMD .venv/bin/python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"
CMD [".venv/bin/manway", "serve"]
