"""The passage figures are written by the project's own code (planning/figures.py)."""

import json

from manway.planning.figures import reward_curves, success_bars, success_vs_time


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


def test_success_against_planning_time_draws_curves_and_budget_markers(tmp_path):
    curves = {"policy (alone)": {"times_s": [0.015, 0.017, 0.02], "targets": 4},
              "rrtconnect (window)": {"times_s": [0.4, 0.9, 2.5], "targets": 3, "budgets": {1.0: 2 / 3, 5.0: 1.0}},
              "prmstar (default)": {"times_s": [], "targets": 3, "budgets": {1.0: 0.0}, "ls": "--"}}
    out = success_vs_time(curves, tmp_path / "f.png")
    w, h = _png_size(out)
    assert w > 800 and h > 500


def test_figures_drawn_from_many_threads_at_once_are_those_drawn_one_by_one(tmp_path):
    """Each figure is its own object (no pyplot state): the console draws from its request
    threads without a lock."""
    from concurrent.futures import ThreadPoolExecutor

    data = [{"a": 1.0, "b": k / 8, "c": 1 - k / 8} for k in range(8)]
    one = [success_bars(d, tmp_path / f"one{k}.png").read_bytes() for k, d in enumerate(data)]
    with ThreadPoolExecutor(8) as ex:
        many = list(ex.map(lambda kd: success_bars(kd[1], tmp_path / f"many{kd[0]}.png").read_bytes(),
                           enumerate(data)))
    assert many == one and len(set(one)) == len(one)


def test_no_figure_module_uses_pyplot():
    import subprocess
    import sys

    code = ("import sys, tempfile, pathlib\n"
            "import manway.planning.figures as f, manway.planning.irm, manway.campaign.report\n"
            "import manway.bench.perception_bench, manway.bench.perception_figures\n"
            "f.success_bars({'a': 1.0}, pathlib.Path(tempfile.mkdtemp()) / 's.png')\n"
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "False", out.stderr[-2000:]
