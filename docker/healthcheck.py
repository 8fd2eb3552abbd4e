"""The image's health check: GET /api/health on the console's own port, 200 or not.

Run by absolute path (``/opt/manway/bin/python /opt/manway/healthcheck.py``), so it does not
depend on the working directory; it follows ``MANWAY_PORT`` and ``MANWAY_HOST``."""

import os
import sys
import urllib.request

host = os.environ.get("MANWAY_HOST", "127.0.0.1")
host = "127.0.0.1" if host in ("", "0.0.0.0", "::") else host
host = f"[{host}]" if ":" in host else host
url = f"http://{host}:{os.environ.get('MANWAY_PORT', '8000')}/api/health"
try:
    with urllib.request.urlopen(url, timeout=2) as r:
        sys.exit(0 if r.status == 200 else 1)
except OSError as e:
    print(f"{url}: {e}", file=sys.stderr)
    sys.exit(1)
