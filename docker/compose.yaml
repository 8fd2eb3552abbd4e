# docker compose -f docker/compose.yaml up --build   (docker/README.md)
services:
  console:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-debian:bookworm-slim}  # a plant's approved Debian bookworm base
    image: manway:latest
    ports:
      # the console (REST, WebSockets, operator page, the 3D view at /viser/); any host port
      # works: the page's WebSockets are accepted from the address the browser used
      - "127.0.0.1:${MANWAY_HOST_PORT:-8000}:8000"
      # the stop line (POST /estop in a process of its own, docs/stop-path.md): publish it on
      # the same number, the page sends its stops to the port the console reports (8001)
      - "127.0.0.1:8001:8001"
    environment:
      # set it to fix the command token (never printed then); unset, one is generated and
      # printed once in the log
      MANWAY_TOKEN: ${MANWAY_TOKEN:-}
      MANWAY_REALTIME_FACTOR: ${MANWAY_REALTIME_FACTOR:-1}
    volumes:
      - manway-data:/data  # the SQLite run log survives restarts
      - manway-keys:/keys  # the log's HMAC key, apart from the log (MANWAY_LOG_KEY_FILE)
    read_only: true  # the image's /opt/manway belongs to root; the console writes /data, /keys, /tmp
    tmpfs:
      - /tmp:size=256m
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped
    # the image's HEALTHCHECK (/opt/manway/healthcheck.py, GET /api/health) applies
volumes:
  manway-data:
  manway-keys:
