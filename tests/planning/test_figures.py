"""The passage figures are written by the project's own code (planning/figures.py)."""

import json

from planning.figures import reward_curves, success_bars


def _png_size(path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_reward_curves_draw_logs_and_held_out_evaluations(tmp_path):
    log = tmp_path / "run_log.csv"
    cols = "steps,mean_return,success_rate,collision_rate,waypoint_rate"
    log.write_text(cols + "\n" + "\n".join(f"{k * 1000},{-400 + k},{0.01 * k},0.9,1.0" for k in range(10)) + "\n")
    (tmp_path / "run.json").write_text(json.dumps({"evaluations": [{"steps": 5000, "success_rate": 0.3}]}))
    out = reward_curves({"run": (log, 0), "missing": (tmp_path / "none.csv", 0)}, tmp_path / "c.png")
    w, h = _png_size(out)
    assert w > 1000 and h > 300


def test_success_bars(tmp_path):
    out = success_bars({"a": 1.0, "b": 0.25}, tmp_path / "s.png", counts={"a": 100, "b": 10})
    assert _png_size(out)[0] > 100
