import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from manway.twin.twin import Twin  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture
def twin():
    t = Twin()
    yield t
    t.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# --- the suite in parallel (make test TEST_WORKERS=4: pytest -n 4) ---------------------------
# A test that shares a module's (or a class's) fixture with its neighbours, or is marked
# ``shared_console``, runs on one worker with them, so the fixture is built once (the browser
# tests, in order on one page; the Ray cluster; a module's console). ``@pytest.mark.xdist_group(name)``
# puts tests of any modules together; ``@pytest.mark.spread`` lets tests that share a module
# fixture go to any worker (each worker then builds it: worth it where it is cheap next to
# the tests). The units go out dearest first (a slow or browser test counts as 20 quick ones),
# so the long ones do not come last. A serial run keeps pytest's order.
#
# xdist's own loadgroup cannot do this under pytest 9 (it renames items through a private
# attribute that pytest 9 no longer reads), so the workers write each test's unit to a file
# the controller's scheduler (xdist's public ``pytest_xdist_make_scheduler`` hook) reads.
UNIT_COST = {"slow": 20, "browser": 20}


def _units_file(controller_pid: int) -> Path:
    import tempfile

    return Path(tempfile.gettempdir()) / f"manway-test-units-{controller_pid}.json"


def _shared_scope(item: pytest.Item) -> str | None:
    """The module or class whose fixture ``item`` shares, or None."""
    if item.get_closest_marker("shared_console"):
        return item.nodeid.split("::")[0]
    info = getattr(item, "_fixtureinfo", None)
    scopes = {defs[-1].scope for defs in (info.name2fixturedefs.values() if info else ()) if defs}
    if "class" in scopes and getattr(item, "cls", None) is not None:
        return item.nodeid.rsplit("::", 1)[0]
    if "module" in scopes or "class" in scopes:
        return item.nodeid.split("::")[0]
    return None


def _unit(item: pytest.Item) -> str:
    mark = item.get_closest_marker("xdist_group")
    if mark:
        return "group " + str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
    if item.get_closest_marker("spread"):
        return item.nodeid
    return _shared_scope(item) or item.nodeid


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not hasattr(config, "workerinput"):  # not an xdist worker: pytest's order
        return
    import json

    units: dict[str, list[pytest.Item]] = {}
    for item in items:
        units.setdefault(_unit(item), []).append(item)

    def cost(group: list[pytest.Item]) -> int:
        return sum(max([1] + [c for m, c in UNIT_COST.items() if it.get_closest_marker(m)]) for it in group)

    items[:] = [it for group in sorted(units.values(), key=cost, reverse=True) for it in group]
    out = _units_file(os.getppid())  # the controller started this worker
    tmp = out.with_suffix(f".{config.workerinput['workerid']}")
    tmp.write_text(json.dumps({it.nodeid: u for u, group in units.items() for it in group}))
    tmp.replace(out)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log):
    """xdist's scope scheduler with the workers' units as its scopes, in their order."""
    if config.getvalue("dist") not in ("load", "loadgroup"):  # another mode asked for: xdist's own
        return None
    import json

    from xdist.scheduler import LoadScopeScheduling

    class UnitScheduling(LoadScopeScheduling):
        units: dict[str, str] | None = None

        def _split_scope(self, nodeid: str) -> str:
            if self.units is None:
                path = _units_file(os.getpid())
                self.units = json.loads(path.read_text())
                path.unlink()
            return self.units.get(nodeid, nodeid)

    config.option.loadscopereorder = False  # the workers' order: the dearest units first
    return UnitScheduling(config, log)
