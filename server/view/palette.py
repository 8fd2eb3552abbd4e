"""The 3D view's colours, from the page's one state-to-colour table (``static/palette.json``,
ISA-101: grey and calm in normal operation; colour is kept for the abnormal)."""

from __future__ import annotations

import json
from functools import cache

from manway.static import STATIC_DIR


@cache
def palette() -> dict:
    return json.loads((STATIC_DIR / "palette.json").read_text())


def view_rgb(layer: str) -> tuple[int, int, int]:
    """The colour of the 3D view's ``layer`` (0-255 RGB); KeyError names the layers."""
    table = palette()["view"]
    if layer not in table:
        raise KeyError(f"no colour for the layer {layer!r}; static/palette.json has {sorted(table)}")
    r, g, b = table[layer]
    return int(r), int(g), int(b)
