"""Drive the whole nozzle-dam task through the console's REST API and print each phase's result."""

from __future__ import annotations

import argparse
import json
import os
import sys
import uuid

import httpx


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the console's address")
    p.add_argument("--token", default=os.environ.get("MANWAY_TOKEN"), help="bearer token (or MANWAY_TOKEN)")
    p.add_argument("--seed", type=int, default=None, help="scenario seed for the scene reset")
    args = p.parse_args(argv)
    if not args.token:
        p.error("a token is needed: --token or MANWAY_TOKEN (printed by `manway serve`)")
    auth = {"Authorization": f"Bearer {args.token}"}
    with httpx.Client(base_url=args.url, headers=auth, timeout=600) as api:
        print("health:", api.get("/api/health").raise_for_status().json())
        comps = api.get("/api/components").raise_for_status().json()
        print("components:", {k: v["available"] for k, v in comps.items()})
        task = api.get("/api/task").raise_for_status().json()
        if task["state"] not in ("IDLE", "DONE"):
            print(f"task is {task['state']} ({task['fault_reason']}); resetting")
        api.post("/api/reset").raise_for_status()
        scene = api.post("/api/scene/reset", json={"seed": args.seed}).raise_for_status().json()
        print("scene:", json.dumps({k: scene["scenario"][k] for k in ("seed", "compartment_w", "robot_start_w")}))
        while True:
            before = api.get("/api/task").raise_for_status().json()
            phase = before["next_phase"]
            if phase is None:
                break
            r = api.post(f"/api/task/phases/{phase}", params={"wait": True},
                         headers={"Idempotency-Key": f"example-{uuid.uuid4()}"})
            r.raise_for_status()
            task = r.json()
            if phase in task["results"]:
                print(f"{phase}: ok {json.dumps(_short(task['results'][phase]))}")
            else:
                print(f"{phase}: {task['state']}: {task['fault_reason']}")
            if task["state"] in ("FAULT", "ESTOP", "DONE"):
                break
        run = api.get(f"/api/runs/{task['run_id']}").raise_for_status().json()
        print("run", run["run_id"], "transitions:", " -> ".join(t["to_state"] for t in run["transitions"]))
        print("final state:", task["state"])
        return 0 if task["state"] == "DONE" else 2


def _short(result: dict, limit: int = 8) -> dict:
    """The result without its long arrays (trajectories, heat maps)."""
    return {k: v for k, v in result.items() if not (isinstance(v, list) and len(v) > limit)}


if __name__ == "__main__":
    sys.exit(main())
