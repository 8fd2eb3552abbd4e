"""The wheel is complete: built from the sources, installed into a fresh venv outside the
checkout, ``manway serve`` comes up healthy, serves the page and finds the committed
policy and the perception model through the installed packages.

Offline and fast: the fresh venv gets the dev venv's third-party packages through a
``.pth`` line (not its editable install of this project: ``.pth`` files in a path added
that way are not run), and the wheel is installed with ``--no-deps``.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import httpx
import pytest

from tests.server.conftest import TOKEN, free_port

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ["pyproject.toml", "README.md", "LICENSE", "manway", "twin", "perception", "planning", "server", "static"]


def _run(*cmd, **kw) -> str:
    out = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300, **kw)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out.stdout


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy: building writes build/ and *.egg-info, never into the checkout
    src.mkdir()
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(p, src / name)
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", src, "-w", tmp / "dist")
    wheel = next((tmp / "dist").glob("manway-*.whl"))
    import zipfile

    top = {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in top if not t.endswith(".dist-info")} == {"manway"}, top  # one import package
    env_dir = tmp / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", env_dir)
    py = env_dir / "bin" / "python"
    site = Path(_run(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").strip())
    (site / "dev_third_party.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "-q", wheel)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run_dir = tmp / "elsewhere"
    run_dir.mkdir()
    return env_dir, site, env, run_dir


def test_the_installed_packages_come_from_the_venv_with_their_data(venv):
    env_dir, site, env, run_dir = venv
    probe = ("import manway.server as server, manway.static as static, manway.twin.constants as c;"
             "import manway.planning.train_policy as t, manway.perception.train as p;"
             "print(server.__file__); print(static.STATIC_DIR); print(c.SCENE_XML); print(t.POLICY_DIR);"
             "print(p.DEFAULT_CHECKPOINT)")
    paths = _run(env_dir / "bin" / "python", "-c", probe, cwd=run_dir, env=env).split()
    for p in paths:
        assert Path(p).resolve().is_relative_to(site.resolve()), p
    for generic in ("twin", "server", "planning", "perception", "static", "campaign"):  # nothing generic on top
        assert not (site / generic).exists(), generic
    assert (Path(paths[1]) / "index.html").is_file() and Path(paths[2]).is_file()
    assert (Path(paths[3]) / "ppo_waypoint.pt").is_file() and Path(paths[4]).is_file()


def test_manway_serve_from_the_wheel_is_healthy_serves_the_page_and_finds_the_policy(venv):
    env_dir, _, env, run_dir = venv
    port = free_port()
    full = {**env, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_VIEWER": "false",
            "MANWAY_DB_PATH": str(run_dir / "runs.sqlite3"), "MANWAY_STOP_PORT": str(free_port())}
    log = open(run_dir / "serve.log", "w")
    proc = subprocess.Popen([env_dir / "bin" / "manway", "serve", "--port", str(port)], cwd=run_dir, env=full,
                            stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        t0 = time.time()
        while True:
            assert proc.poll() is None, (run_dir / "serve.log").read_text()[-3000:]
            assert time.time() - t0 < 90, "manway serve did not come up"
            try:
                health = httpx.get(url + "/api/health", timeout=1)
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        assert health.status_code == 200 and health.json()["status"] == "ok"
        page = httpx.get(url + "/")
        assert page.status_code == 200 and "<title>Manway operator console</title>" in page.text
        assert httpx.get(url + "/static/console.js").status_code == 200
        comps = httpx.get(url + "/api/components").json()
        assert comps["policy"]["available"] and comps["policy"]["reason"] == "policy passage_dagger", comps["policy"]
        assert comps["perception"]["available"], comps["perception"]
    finally:
        proc.terminate()
        proc.wait(20)
        log.close()
    assert not list(run_dir.glob("docs")) and not (ROOT / "build").exists()


def test_every_package_folder_is_in_the_wheel_under_manway():
    """pyproject.toml lists the packages (its folders are mapped under ``manway``): a new
    package folder missing from the list would be missing from the wheel."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = set()
    for name, folder in cfg["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((name, *rel)))
    assert found == listed, (found - listed, listed - found)
