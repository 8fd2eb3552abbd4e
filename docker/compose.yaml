services:
  console:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8000:8000"
      - "8080:8080"
    environment:
      MANWAY_HOST: 0.0.0.0
      MANWAY_DB_PATH: /data/manway_runs.sqlite3
    volumes:
      - manway-data:/data
    healthcheck:
      test: ["CMD", ".venv/bin/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
      timeout: 3s
      start_period: 30s
volumes:
  manway-data:
