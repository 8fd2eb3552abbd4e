"""The operator page (``index.html``, ``console.js``, ``console.css``), shipped as package
data: the service finds it through this package, in a checkout or installed."""

from importlib.resources import files
from pathlib import Path

STATIC_DIR = Path(str(files(__name__)))
