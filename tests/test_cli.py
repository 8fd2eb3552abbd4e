"""The ``manway`` command: benchmarks print exactly one JSON object on stdout."""

import json
import os
import subprocess
import sys

import pytest


def test_bench_twin_prints_one_json_object():
    out = subprocess.run([sys.executable, "-m", "manway.cli", "bench", "twin", "--json"],
                         capture_output=True, text=True, timeout=300, check=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    result = json.loads(lines[0])
    for key in ("step_realtime_factor", "collision_check_us", "rgbd_ms"):
        assert result[key] > 0
    import mujoco

    assert result["versions"]["mujoco"] == mujoco.__version__  # every record names its stack
    assert {"numpy", "torch", "open3d", "ompl", "python"} <= set(result["versions"])
    assert "bench twin" in out.stderr


def test_bad_input_gives_one_error_line_naming_what_was_expected(capsys):
    from manway.cli import main

    assert main(["train", "policy", "--finetune"]) == 2  # nothing to fine-tune: refused before training
    err = capsys.readouterr().err
    assert "manway: error:" in err and "--resume NAME" in err and "Traceback" not in err


def test_log_verify_checks_a_copy_offline_and_names_a_cut_tail(tmp_path, capsys):
    import shutil
    import sqlite3

    from manway.cli import main
    from manway.server.runlog import RunLog

    log = RunLog(tmp_path / "runs.sqlite3")
    for k in range(20):
        log.append("command", "gripper", {"on": k % 2 == 0})
    key = log.key.decode()
    log.close()
    copy = tmp_path / "audit"
    copy.mkdir()
    for suffix in ("", ".head"):  # the database and its signed head; the key stays with the auditor
        shutil.copy(str(log.path) + suffix, copy / ("runs.sqlite3" + suffix))
    assert main(["log", "verify", str(copy / "runs.sqlite3"), "--key", key]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["rows"] == 20 and out["head"].endswith("runs.sqlite3.head")
    db = sqlite3.connect(copy / "runs.sqlite3")
    db.execute("DELETE FROM log WHERE id > 15")
    db.commit()
    db.close()
    assert main(["log", "verify", str(copy / "runs.sqlite3"), "--key", key]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"] and out["first_bad_id"] == 16 and "tail was cut off" in out["reason"]
    assert main(["log", "verify", str(copy / "runs.sqlite3")]) == 2  # no key file in the copy: said, not guessed
    assert "its key file" in capsys.readouterr().err


@pytest.mark.slow  # two full IRM searches in a fresh process (~10 s idle, 23 s at load 10)
def test_site_check_builds_the_twin_renders_and_summarises(tmp_path):
    png = tmp_path / "overview.png"
    out = subprocess.run([sys.executable, "-m", "manway.cli", "site", "check", "two_16in_mirror", "--out", str(png),
                          "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    [line] = [ln for ln in out.stdout.splitlines() if ln.strip()]
    res = json.loads(line)
    assert res["ok"] and res["site"] == "two_16in_mirror" and len(res["sha256"]) == 64 and res["divider"]
    rows = {r["manway"]: r for r in res["manways"]}
    assert set(rows) == {"hot", "cold"} and rows["hot"]["job"]
    for r in rows.values():
        assert r["diameter_m"] == 0.40 and r["segment_clearance_m"] == pytest.approx(0.40 - 0.3077, abs=1e-3)
        assert r["seat_behind_wall_m"] == pytest.approx(0.3975) and r["reachable_base_poses"] > 0
        assert 0 < r["irm"]["feasible_poses"] < r["irm"]["poses"]
    # mirror images: b_opt's y and yaw mirrored, within a cell and a yaw step
    h, c = rows["hot"]["irm"]["b_opt_c"], rows["cold"]["irm"]["b_opt_c"]
    assert h[0] == pytest.approx(c[0], abs=0.009) and h[1] == pytest.approx(-c[1], abs=0.005)
    assert h[2] == pytest.approx(-c[2], abs=0.6)
    assert rows["hot"]["policy_covers"] and not rows["cold"]["policy_covers"]  # its seat is mirrored
    import numpy as np
    from PIL import Image

    img = Image.open(png)
    assert img.size == (1280, 720) and np.unique(np.asarray(img.convert("L"))).size > 50  # a real render


def test_site_check_without_the_irm_summarises_and_renders(tmp_path, capsys):
    from manway.cli import main

    png = tmp_path / "o.png"
    assert main(["site", "check", "two_50cm_deep", "--no-irm", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert "site two_50cm_deep" in out and "divider yes" in out and out.rstrip().endswith("ok")
    assert "hot (job): Ø0.500 m in a 0.150 m wall, the segment clears by 192 mm; seat 0 0.580 m behind the wall" in out
    assert "cold: Ø0.500 m" in out and "committed policy: does not cover it" in out and png.stat().st_size > 10_000


def test_site_check_wants_a_png_for_the_overview(tmp_path, capsys):
    from manway.cli import main

    assert main(["site", "check", "two_50cm_deep", "--no-irm", "--out", str(tmp_path / "overview")]) == 2
    err = capsys.readouterr().err
    assert "--out is the overview image: a file name ending in .png" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_site_check_lists_every_problem_of_a_bad_file(tmp_path, capsys):
    from manway.cli import main
    from manway.twin.site import SITES_DIR

    text = (SITES_DIR / "testbed.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("diameter_m = 0.45", "diameter_m = 0.30").replace("mass_kg = 2.5", "mass_kg = 0"))
    assert main(["site", "check", str(bad), "--no-irm"]) == 2
    err = capsys.readouterr().err
    assert "2 problems" in err and "manways[0].diameter_m = 0.3: too small for the segment" in err
    assert "segments.mass_kg = 0" in err and "Traceback" not in err


def test_evaluate_refuses_a_site_the_committed_policy_does_not_cover(capsys, tmp_path, monkeypatch):
    from manway.cli import main
    from manway.site_prepare import SITE_DIR_ENV

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))  # no prepared directory, so no policy of its own
    monkeypatch.delenv(SITE_DIR_ENV, raising=False)
    assert main(["evaluate", "--site", "two_50cm_deep", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "not covered by the committed passage policy" in err and "nothing was run" in err
    assert "no prepared directory is in use" in err
    assert "diameter 0.5 m" not in err  # 0.50 is inside the measured envelope
    assert "wall 0.15 m is outside 0.1-0.105 m" in err and "centre 1.2 m high" in err


def test_site_prepare_refuses_a_bad_site_before_any_work(tmp_path, capsys):
    from manway.cli import main
    from manway.twin.site import SITES_DIR

    text = (SITES_DIR / "testbed.toml").read_text()
    for old, new in (("diameter_m = 0.45", "diameter_m = 0.30"),  # five fields wrong at once
                     ("face_center_m = [0.3975, 0.12, 0.7697]", "face_center_m = [0.3975, 0.78, 0.7697]"),
                     ("mass_kg = 2.5", "mass_kg = -1.0"), ('grip_face = "+z"', 'grip_face = "top"'),
                     ("manway_center_z_m = 0.003", "manway_center_z_m = 0.3")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "prepared"
    assert main(["site", "prepare", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "5 problems" in err and "Traceback" not in err
    assert "manways[0].diameter_m = 0.3: too small for the segment" in err
    for field in ("manways[0].nozzle.seats[0].face_center_m = [0.3975, 0.78, 0.7697]", "segments.mass_kg = -1.0",
                  "segments.grip_face = 'top'", "uncertainty.manway_center_z_m = 0.3"):
        assert field in err, field
    assert not out.exists()  # nothing written
    src = __import__("manway.site_prepare", fromlist=["x"])._source_root()
    assert main(["site", "prepare", "testbed", "--out", str(src / "prepared_here")]) == 2
    assert "inside the source tree" in capsys.readouterr().err and not (src / "prepared_here").exists()


def test_a_site_policy_needs_dagger_a_site_and_an_out_dir(tmp_path, capsys):
    from manway.cli import main

    for argv in (["train", "policy", "--site", "two_42cm_thin", "--out-dir", str(tmp_path)],  # not --dagger
                 ["train", "policy", "--dagger", "--site", "two_42cm_thin"],  # nowhere to write
                 ["train", "policy", "--dagger", "--manway", "hot", "--out-dir", str(tmp_path)]):  # no site
        assert main(argv) == 2
        assert "--dagger --site FILE" in capsys.readouterr().err
    assert main(["train", "policy", "--dagger", "--site", "two_42cm_thin", "--out-dir", "planning/policies"]) == 2
    assert "inside the source tree" in capsys.readouterr().err
    assert main(["site", "prepare", "two_42cm_thin", "--out", str(tmp_path / "d"), "--manway", "side"]) == 2
    assert "no man-way ['side']; it has ['hot', 'cold']" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written


def _source_status() -> str:
    root = __import__("manway.site_prepare", fromlist=["x"])._source_root()
    out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all", "--ignored", "--", ".",
                          ":(exclude).venv"], cwd=root, capture_output=True, text=True, check=True).stdout
    # Python's own bytecode and the tools' caches are not the library's writing
    return "\n".join(ln for ln in out.splitlines() if not any(k in ln for k in ("__pycache__", "_cache/")))


@pytest.mark.slow  # one full IRM search and the twin's build (~10 s idle)
def test_site_prepare_outside_the_envelope_blocks_training_and_resumes(tmp_path, capsys, monkeypatch):
    """A testbed with a 0.12 m wall (outside the committed policy's 0.100-0.105 m): prepare
    (``--no-train``) builds it, searches its IRM into the site directory, says the policy
    does not cover it and ends blocked without training, writing nowhere but --out; a second run with
    --resume does no step again; the console's own IRM search (serve/evaluate --site) then
    reads the directory's cache instead of searching."""
    import numpy as np

    from manway.cli import main
    from manway.planning import irm as irm_mod
    from manway.planning.irm import DISK_CACHE_ENV
    from manway.server.task.phases.plan_base import BasePlacement
    from manway.server.task.sim import SimLoop
    from manway.site_prepare import use_prepared
    from manway.twin.plant import site_scene_path
    from manway.twin.plant_model import PlantModel
    from manway.twin.site import SITES_DIR, load_site
    from manway.twin.twin import Twin

    thick = tmp_path / "thick.toml"
    text = (SITES_DIR / "testbed.toml").read_text()
    assert text.count("wall_thickness_m = 0.10\n") == 1 and text.count("x_m = [0.10, 1.10]") == 1
    thick.write_text(text.replace("wall_thickness_m = 0.10\n", "wall_thickness_m = 0.12\n")
                     .replace("x_m = [0.10, 1.10]", "x_m = [0.12, 1.10]"))  # the chamber behind the wall
    out = tmp_path / "prepared"
    xdg = tmp_path / "xdg"
    monkeypatch.setenv("XDG_DATA_HOME", str(xdg))  # the default site directory: must stay unused
    monkeypatch.delenv(DISK_CACHE_ENV, raising=False)
    monkeypatch.delenv("MANWAY_SITE_DIR", raising=False)  # use_prepared sets it below
    before = _source_status()
    assert main(["site", "prepare", str(thick), "--out", str(out), "--json", "--no-train"]) == 1  # blocked
    captured = capsys.readouterr()
    first = json.loads(captured.out)
    assert "check" in captured.err and "irm.hot" in captured.err  # the progress on stderr
    [row] = first["manways"]
    st = row["steps"]
    assert st["coverage"]["result"]["covered"] is False
    assert any("wall 0.12 m is outside" in g for g in st["coverage"]["result"]["gaps"])
    assert st["policy"]["status"] == "blocked" and st["policy"]["result"]["trained"] is False
    assert st["verify"]["status"] == "skipped" and st["campaign"]["status"] == "skipped"
    irm = st["irm"]["result"]
    assert st["irm"]["status"] == "done" and 0 < irm["feasible_poses"] < irm["poses"]
    assert (out / irm["cache_file"]).is_file() and (out / "overview.png").stat().st_size > 10_000
    per = irm["perceived"]  # the plant model PERCEIVE leaves at the design: its own geometry, its own search
    assert per["plant_geometry_id"] != irm["plant_geometry_id"] and (out / per["cache_file"]).is_file()
    assert (out / "site.toml").read_text() == thick.read_text()
    assert not any(r["resumed"] for r in [s for s in st.values()])
    # written nowhere but --out: not beside the file, not the default directory, not the source tree
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prepared", "thick.toml"]
    assert _source_status() == before
    # a second run resumes: every step's inputs match, none is run again
    assert main(["site", "prepare", str(thick), "--out", str(out), "--resume", "--no-train"]) == 1
    table = capsys.readouterr().out
    assert "NOT COVERED, not trained" in table and "wall 0.12 m is outside" in table and "NOT READY" in table
    again = json.loads((out / "prepare.json").read_text())
    assert all(s["resumed"] for s in again["manways"][0]["steps"].values())
    assert again["manways"][0]["wall_s"] == 0 and again["manways"][0]["steps"]["irm"]["result"] == irm
    # serve / evaluate --site point this process at the directory's IRM cache ...
    site = load_site(str(thick))
    assert use_prepared(site, out) == out
    assert os.environ[DISK_CACHE_ENV] == str(out / "irm")
    with pytest.raises(Exception, match="not a prepared directory"):
        use_prepared(load_site("testbed"), out)
    # ... and the console's PLAN_BASE search (its own twin, checker and design prior) is that
    # file: the stored search's stats, not a new search's
    irm_mod._CACHE.clear()
    twin = Twin(site_scene_path(site), site=site)
    try:
        twin.reset(seed=0)
        res, _ = BasePlacement().search(SimLoop(twin), 0.01)
        # PLAN_BASE of a run: the plant model PERCEIVE leaves when its fit sees the design
        # (a perceived pose 3 mm and 0.2 deg off the truth, an along-wall spread under the 1 mm floor)
        t = twin.compartment_transform()
        seen_w = (t[0, 3] - 0.003, t[1, 3] + 0.002, np.arctan2(t[1, 0], t[0, 0]) + np.deg2rad(0.2))
        plant = PlantModel.from_perception(seen_w, {"model": "design", "y_spread_m": 0.0004, "seen": {}}, 7,
                                           site=site)
        res_run, _ = BasePlacement().search(SimLoop(twin), 0.01, plant=plant)
    finally:
        twin.close()
    assert res.stats.seconds == pytest.approx(irm["search_seconds"], abs=1e-9)
    assert np.allclose(np.asarray(res.b_opt)[:2], irm["b_opt_c"][:2], atol=1e-4)
    assert res_run.stats.seconds == pytest.approx(per["search_seconds"], abs=1e-9)
    irm_mod._CACHE.clear()
