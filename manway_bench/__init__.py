"""Benchmarks behind ``manway bench NAME``: each takes the parsed arguments, returns a dict."""

from __future__ import annotations

from manway_bench.twin_bench import bench_twin

BENCHES = {"twin": bench_twin}
