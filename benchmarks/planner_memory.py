"""Learned-planner memory: the estimate of ``rf_sb3.planner_memory`` against a measurement.

    python benchmarks/planner_memory.py --out results/planner_memory   # planner_memory.md + .csv

Each configuration (areas N, missions decoded together B, dense or k-NN encoder) runs in a fresh
Python process: a random-initialised ``RouteFormerPolicy`` (d = 128, 3 layers, CPU, 1 thread)
decodes B paper-regime missions greedily without gradients; the measurement is the rise of the
process's peak resident set over the decode (reset through ``/proc/self/clear_refs``; Linux only).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [
    (50, 1, None),
    (100, 1, None),
    (200, 1, None),
    (200, 8, None),
    (200, 1, 16),
    (200, 8, 16),
    (300, 1, None),
]

CHILD = """
import json, sys
from pathlib import Path
import torch as th
th.set_num_threads(1)
import envs
from envs import CoverageRoutingEnv
from rf_sb3.policy import RouteFormerPolicy, reset_observation, to_tensors
from rf_sb3.policy.player import rollout

def status(field):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024

n, b, knn = json.loads(sys.argv[1])
env = CoverageRoutingEnv(n_areas=n, max_areas=n, action_mode="joint")
policy = RouteFormerPolicy(env.observation_space, env.action_space, lambda _: 1e-4, knn=knn)
policy.set_training_mode(False)
obs = to_tensors(reset_observation(envs.make_missions("paper", n, b, seed=0), max_areas=n))
with th.no_grad():
    Path("/proc/self/clear_refs").write_text("5")
    before = status("VmRSS")
    rollout(policy, obs, deterministic=True)
    print(json.dumps({"peak": status("VmHWM") - before}))
"""


def measure(n: int, b: int, knn: int | None) -> int:
    """Peak resident-set rise in bytes of one greedy decode in a fresh process."""
    res = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps([n, b, knn])],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return int(json.loads(res.stdout.strip().splitlines()[-1])["peak"])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "planner_memory", help="output folder")
    args = parser.parse_args()
    from rf_sb3.planner_memory import DEFAULT_LIMIT_MB, planner_memory_bytes

    csv_rows: list[dict] = []
    rows = [
        "| N | B | encoder | measured | estimate |",
        "|---:|---:|---|---:|---:|",
    ]
    for n, b, knn in CONFIGS:
        got = measure(n, b, knn)
        est = planner_memory_bytes(n, b, 128, knn)
        graph = "dense" if knn is None else f"knn={knn}"
        rows.append(f"| {n} | {b} | {graph} | {got / 2**20:.0f} MiB | {est / 2**20:.0f} MiB |")
        csv_rows.append(
            {"N": n, "B": b, "encoder": graph, "measured_mib": got / 2**20, "estimate_mib": est / 2**20}
        )
        print(rows[-1], flush=True)
    limit_n = max(
        n for n in range(10, 2000, 10) if planner_memory_bytes(n, 8, 128, None) <= DEFAULT_LIMIT_MB * 2**20
    )
    body = (
        "`python benchmarks/planner_memory.py`: peak resident-set rise of one greedy decode by a "
        "random-initialised `RouteFormerPolicy` (d = 128, 3 layers, CPU, 1 thread) in a fresh process, "
        "against `rf_sb3.planner_memory.planner_memory_bytes`. The dense encoder's edge tensors are "
        "`O(N² d)` per mission, but without gradients the encoder takes one mission at a time once "
        "`N · E · d` exceeds its chunk (2^21 floats), so B multiplies only the `O(B · N · d)` decoder "
        f"state. The planner refuses a request whose estimate exceeds {DEFAULT_LIMIT_MB} MiB "
        "(`RF_SB3_PLANNER_MEMORY_MB` changes it) with a `PlannerMemoryError` naming the limit; "
        f"with the default limit, 8 symmetries of one dense mission fit up to N = {limit_n}.\n\n"
        + "\n".join(rows)
    )
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_common import write_csv, write_report

    write_report(body, args.out / "planner_memory.md")
    write_csv(csv_rows, args.out / "planner_memory.csv")


if __name__ == "__main__":
    main()
