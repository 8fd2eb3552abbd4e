services:
  console:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8000:8000"  # the console (REST, WebSockets, operator page, the 3D view at /viser/)
    environment:
      MANWAY_HOST: 0.0.0.0
      MANWAY_DB_PATH: /data/manway_runs.sqlite3
      # set it to fix the command token; unset, one is generated and printed in the log
      MANWAY_TOKEN: ${MANWAY_TOKEN:-}
      MANWAY_REALTIME_FACTOR: ${MANWAY_REALTIME_FACTOR:-1}
      # a browser at http://localhost:8000 sends this Origin on its WebSockets
      MANWAY_WS_ORIGINS: '["http://localhost:8000", "http://127.0.0.1:8000"]'
    volumes:
      - manway-data:/data  # the SQLite run log survives restarts
    stop_signal: SIGTERM
    restart: unless-stopped
    healthcheck:
      test: ["CMD", ".venv/bin/python", "-c", "import urllib.request, sys; r = urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2); sys.exit(0 if r.status == 200 else 1)"]
      interval: 10s
      timeout: 3s
      start_period: 60s
      retries: 3
volumes:
  manway-data:
