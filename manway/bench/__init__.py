"""Benchmarks behind ``manway bench NAME``: each takes the parsed arguments, returns a dict."""

from __future__ import annotations

from manway.bench.ablation_bench import bench_ablation
from manway.bench.console_bench import bench_console
from manway.bench.insert_bench import bench_insert
from manway.bench.irm_bench import bench_irm
from manway.bench.navigation_bench import bench_navigation
from manway.bench.perception_bench import bench_perception
from manway.bench.planners_bench import bench_planners
from manway.bench.server_bench import bench_server
from manway.bench.soak_bench import bench_soak
from manway.bench.train_bench import bench_train
from manway.bench.twin_bench import bench_twin
from manway.bench.verify_bench import bench_verify

BENCHES = {"irm": bench_irm, "navigation": bench_navigation, "planners": bench_planners, "server": bench_server,
           "train": bench_train, "twin": bench_twin}
BENCHES["perception"] = bench_perception
BENCHES["insert"] = bench_insert
BENCHES["soak"] = bench_soak
BENCHES["ablation"] = bench_ablation
BENCHES["verify"] = bench_verify
BENCHES["console"] = bench_console
