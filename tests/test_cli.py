"""The ``manway`` command: benchmarks print exactly one JSON object on stdout."""

import json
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


def test_evaluate_refuses_a_site_the_committed_policy_does_not_cover(capsys):
    from manway.cli import main

    assert main(["evaluate", "--site", "two_50cm_deep", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "not covered by the committed passage policy" in err and "nothing was run" in err
    assert "diameter 0.5 m" not in err  # 0.50 is inside the measured envelope
    assert "wall 0.15 m is outside 0.1-0.105 m" in err and "centre 1.2 m high" in err
