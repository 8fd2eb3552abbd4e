"""A console for a site file: the twin is the site's, the plant model's prior its design,
/api/health names it, and each run's log records the file's sha256."""

import hashlib

import pytest

from manway.server.api.main import create_app
from manway.twin.errors import InvalidInputError
from manway.twin.site import SITES_DIR
from tests.server.conftest import client_for, settings


def test_a_console_for_a_site_serves_its_twin_and_names_it(tmp_path):
    app = create_app(settings(tmp_path, site="two_16in_mirror", site_manway="cold"))
    with client_for(app) as c:
        con = app.state.console
        h = c.get("/api/health").json()
        sha = hashlib.sha256((SITES_DIR / "two_16in_mirror.toml").read_bytes()).hexdigest()
        assert h["site"] == {"name": "two_16in_mirror", "manway": "cold", "sha256": sha, "built_from": "the site file",
                             "manways": ["hot", "cold"]}  # the site's man-ways, for the job's start control
        twin = con.sim.twin
        assert twin.site.job.manway == "cold" and twin.model.geom("divider") is not None
        assert twin.model.geom("rim_hot_00") is not None  # C at the cold man-way: the hot one is the other
        plant = con.motion.plant_model()
        assert plant.site == "two_16in_mirror" and plant.manway_id == "cold" and plant.manway_diameter_m.value == 0.40
        con.machine.step()  # a run starts: its log says which site it ran on
        con.machine.abort()
        assert con.log.flush(30)  # the log commits in groups, in its own thread: read it once committed
        rows = con.log.rows(kind="event", name="site")
        assert rows and rows[-1].payload["sha256"] == sha and rows[-1].run_id == con.machine.run_id


def test_a_site_and_the_as_built_settings_do_not_combine(tmp_path):
    from manway.server.task.components import load_components
    from manway.server.task.console import Console

    with pytest.raises(InvalidInputError, match="cannot be combined"):
        Console(settings(tmp_path, site="testbed", plant_manway_diameter_m=0.40), load_components())
