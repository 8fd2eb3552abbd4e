"""``manway.client`` needs httpx and pydantic only: it imports in a fresh venv that holds
nothing else (no torch, MuJoCo, numpy, FastAPI), and parses a record there."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "mujoco", "numpy", "fastapi", "starlette", "scipy", "open3d", "uvicorn")
PROBE = f"""
import importlib.util, sys
import manway.client
from manway.client import Client, models
s = models.TaskStatus.model_validate_json(sys.stdin.read())
assert s.state is models.TaskState.IDLE and s.holds.before_insert
missing = [m for m in {HEAVY!r} if importlib.util.find_spec(m) is not None]
loaded = sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))
print("installed:", missing, "loaded:", loaded)
"""
STATUS = ('{"state": "IDLE", "busy": false, "next_phase": "PERCEIVE", "fault_reason": null, "run_id": null, '
          '"phase_started": null, "results": {}, "hold": null, "holds": {"after_perceive": false, '
          '"before_insert": true}}')


def _closure(*names: str) -> list[metadata.Distribution]:
    """The installed distributions ``names`` need (their requirements, no extras)."""
    out, seen, todo = [], set(), list(names)
    while todo:
        dist = metadata.distribution(todo.pop())
        key = dist.metadata["Name"].lower()
        if key in seen:
            continue
        seen.add(key)
        out.append(dist)
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return out


def test_the_client_imports_in_a_venv_with_only_httpx_and_pydantic(tmp_path):
    env = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", env], check=True, timeout=120)
    deps = tmp_path / "deps"
    deps.mkdir()
    site = Path(sysconfig.get_paths()["purelib"])
    for dist in _closure("httpx", "pydantic"):  # each distribution's top-level files, linked
        for top in {Path(f).parts[0] for f in dist.files or [] if not str(f).startswith("..")}:
            if not (deps / top).exists() and (site / top).exists():
                (deps / top).symlink_to(site / top)
    (deps / "manway").symlink_to(ROOT / "manway")  # the package's own folder, as in the wheel
    py = env / "bin" / "python"
    purelib = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (Path(purelib) / "deps.pth").write_text(f"{deps}\n")
    out = subprocess.run([py, "-c", PROBE], input=STATUS, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path, env={"PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "installed: [] loaded: []"
    assert {d.metadata["Name"].lower() for d in _closure("httpx", "pydantic")} >= {"httpx", "pydantic"}
