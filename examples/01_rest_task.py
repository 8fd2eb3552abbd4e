"""Drive the whole nozzle-dam task through the console's REST API and print each phase's result."""

from __future__ import annotations

import argparse
import json
import os
import sys

from manway.client import Client, models
from manway.client.errors import StateConflict


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the console's address")
    p.add_argument("--token", default=os.environ.get("MANWAY_TOKEN"), help="bearer token (or MANWAY_TOKEN)")
    p.add_argument("--seed", type=int, default=None, help="scenario seed for the scene reset")
    p.add_argument("--station", default="example 01", help="this script's station name (shown in the run log)")
    args = p.parse_args(argv)
    if not args.token:
        p.error("a token is needed: --token or MANWAY_TOKEN (printed by `manway serve`)")
    with Client(args.url, token=args.token, station=args.station) as api:
        print("health:", api.health().model_dump(mode="json"))
        print("components:", {k: v.available for k, v in api.components().items()})
        try:  # one station commands: this script takes command only when nobody holds it
            api.claim_command()
        except StateConflict as e:
            print(f"not starting: {e.detail}", file=sys.stderr)
            return 3
        task = api.task()
        stop = api.command().stop_by
        if stop is not None and stop.station != args.station:  # never release another station's stop
            print(f"not starting: the e-stop was latched by {stop.station} ({stop.client}, via {stop.via}); "
                  "that station releases it", file=sys.stderr)
            api.release_command()
            return 3
        if task.state not in (models.TaskState.IDLE, models.TaskState.DONE):
            print(f"task is {task.state.value} ({task.fault_reason}); resetting")
        api.reset()
        scene = api.reset_scene(seed=args.seed).scenario
        print("scene:", json.dumps(scene.model_dump(mode="json", include={"seed", "compartment_w", "robot_start_w"})))
        while (phase := api.task().next_phase) is not None:
            task = api.task_phase(phase, wait=True)  # only the next phase starts: a retry cannot run two
            if phase in task.results:
                print(f"{phase.value}: ok {json.dumps(_short(task.results[phase].model_dump(mode='json')))}")
            else:
                print(f"{phase.value}: {task.state.value}: {task.fault_reason}")
            if task.state in (models.TaskState.FAULT, models.TaskState.ESTOP, models.TaskState.DONE):
                break
        run = api.run(task.run_id)
        print("run", run.run_id, "transitions:", " -> ".join(t.to_state for t in run.transitions))
        print("final state:", task.state.value)
        api.release_command()
        return 0 if task.state is models.TaskState.DONE else 2


def _short(result: dict, limit: int = 8) -> dict:
    """The result without its long arrays (trajectories, heat maps)."""
    return {k: v for k, v in result.items() if not (isinstance(v, list) and len(v) > limit)}


if __name__ == "__main__":
    sys.exit(main())
