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
