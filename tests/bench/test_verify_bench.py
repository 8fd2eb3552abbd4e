"""``manway bench verify`` times verify on the policy's passages against the point-by-point
check, reports their agreement and the load, and writes its JSON only where told."""

import argparse
import json

from manway.bench.verify_bench import bench_verify


def test_the_verify_bench_reports_times_agreement_and_load(tmp_path):
    args = argparse.Namespace(targets=2, seed=11, repeats=1, out=str(tmp_path / "out"))
    r = bench_verify(args)
    assert r["passages"] == 2 and r["verified"] == 2
    assert r["agreement"]["same_first_collision"] == 2 and r["agreement"]["max_clearance_diff_m"] < 1e-6
    for key in ("verify_ms", "check_path_ms", "screen_ms"):
        assert 0 < r[key]["median"] <= r[key]["p90"] <= r[key]["max"]
    pbp = r["point_by_point"]
    assert pbp["total_ms"]["median"] > 0 and pbp["in_collision_ms"]["median"] > 0
    assert len(r["load_1min"]) == 2 and 900 < r["points"]["median"] < 1100
    saved = json.loads((tmp_path / "out" / "verify_bench.json").read_text())
    assert saved["verify_ms"] == r["verify_ms"] and "mujoco" in saved["versions"]
