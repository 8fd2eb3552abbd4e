"""The ``manway`` command: benchmarks print exactly one JSON object on stdout."""

import json
import subprocess
import sys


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
