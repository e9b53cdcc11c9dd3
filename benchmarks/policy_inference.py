"""Greedy-planning throughput of RouteFormerPolicy at n = 20 against the ``two_stage`` solver.

A full greedy plan = build the reset observations, encode once, decode ``n`` steps on the
encoding (``RouteFormerPolicy.rollout``). Batch 1, 64 and 1024; dense and k-NN encoders; the
solver runs one mission at a time in the same process. Writes ``### Inference`` of the
``## Policy`` section of ``docs/benchmarks.md``.

    python benchmarks/policy_inference.py [--knn 10] [--repeats 3] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch as th
from policy_common import machine, write_subsection

from envs import make_missions
from rf_sb3.policy import RouteFormerPolicy, reset_observation, to_tensors
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.solvers import solve

N = 20


def time_policy(policy: RouteFormerPolicy, missions: list, batch: int, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` wall times (ms per batch) of the parts of a greedy plan."""
    best = {"obs": np.inf, "encode": np.inf, "decode": np.inf, "total": np.inf, "cpu": np.inf}
    chunks = [missions[s : s + batch] for s in range(0, len(missions), batch)]
    with th.inference_mode():
        policy.rollout(to_tensors(reset_observation(chunks[0])), deterministic=True)  # warm-up
        for _ in range(repeats):
            acc = dict.fromkeys(best, 0.0)
            c0 = time.process_time()
            for chunk in chunks:
                t0 = time.perf_counter()
                obs = to_tensors(reset_observation(chunk))
                t1 = time.perf_counter()
                enc = policy.encode(obs)
                t2 = time.perf_counter()
                policy.rollout(obs, deterministic=True, encoding=enc)
                t3 = time.perf_counter()
                acc["obs"] += t1 - t0
                acc["encode"] += t2 - t1
                acc["decode"] += t3 - t2
                acc["total"] += t3 - t0
            acc["cpu"] = time.process_time() - c0
            for k in best:
                best[k] = min(best[k], acc[k] / len(chunks) * 1e3)
    return best


def time_solver(missions: list, method: str) -> float:
    """Missions per second of a solver, one mission at a time (after a warm-up call)."""
    solve(missions[0], method)
    t = time.perf_counter()
    for m in missions:
        solve(m, method)
    return len(missions) / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--knn", type=int, default=10, help="k of the k-NN variant")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--missions", type=int, default=2048, help="missions at batch 1024 (64: / 2, 1: / 16)")
    ap.add_argument("--no-write", action="store_true", help="print only, do not edit docs/benchmarks.md")
    args = ap.parse_args()
    args.load_before = os.getloadavg()[0]

    missions = make_missions("paper", N, args.missions, seed=4020)
    solver_set = missions[:200]
    rows = []
    solver_rate = {m: time_solver(solver_set, m) for m in ("two_stage", "nearest")}
    print("solvers missions/s:", solver_rate, flush=True)
    for knn in (None, args.knn):
        th.manual_seed(0)
        policy = RouteFormerPolicy(observation_space(N), action_space(N), lambda _: 1e-4, knn=knn)
        policy.set_training_mode(False)
        for batch, threads in ((1, 1), (1, 2), (64, 1), (64, 2), (1024, 1), (1024, 2)):
            th.set_num_threads(threads)
            count = {1: args.missions // (16 * threads), 64: args.missions // 2}.get(batch, args.missions)
            t = time_policy(policy, missions[:count], batch, args.repeats)
            rate = batch / t["total"] * 1e3  # missions/s from wall time
            row = {
                "encoder": "dense" if knn is None else f"k-NN (k={knn})",
                "batch": batch,
                "threads": threads,
                **t,
                "rate": rate,
                "ratio": rate / solver_rate["two_stage"],
            }
            rows.append(row)
            print(row, flush=True)
    th.set_num_threads(2)
    after = {m: time_solver(solver_set, m) for m in ("two_stage", "nearest")}
    print("solvers missions/s after:", after, flush=True)
    solver_rate = {m: (solver_rate[m] + after[m]) / 2 for m in solver_rate}  # mean of before and after
    for r in rows:
        r["ratio"] = r["rate"] / solver_rate["two_stage"]
    write_table(rows, solver_rate, args)
    write_parameters(args)


def count(module: th.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def write_parameters(args: argparse.Namespace) -> None:
    """Exact parameter counts of the paper configuration (``L = 3``, ``d = 128``, 8/1/1 heads)."""
    lines = [
        "| configuration | encoder | Network I (area) | Network II (start) | Network III (pattern) "
        "| actor total | critic head | total |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, kw in (
        ("default (`head_context=True`, `mode_dim=32`)", {}),
        ("paper form of II/III (`head_context=False`)", {"head_context": False}),
    ):
        p = RouteFormerPolicy(observation_space(N), action_space(N), lambda _: 1e-4, **kw)
        parts = [count(p.encoder), *(count(p.decoders[h]) for h in ("area", "start", "pattern"))]
        lines.append(
            f"| {label} | {parts[0]:,} | {parts[1]:,} | {parts[2]:,} | {parts[3]:,} | {sum(parts):,} | "
            f"{count(p.critic):,} | {count(p):,} |"
        )
    text = (
        "Paper configuration (L = 3, d1 = 128, 8 heads in Network I, 1 in II and III, d2 = d3 = 32). The paper "
        "reports about 360 k; the last encoder layer has no edge update (its output would be unused), and the "
        "critic head is only used by actor-critic algorithms.\n\n" + "\n".join(lines)
    )
    print(text)
    if not args.no_write:
        write_subsection("Parameters", text)


def write_table(rows: list[dict], solver_rate: dict[str, float], args: argparse.Namespace) -> None:
    lines = [
        f"Greedy plan of paper-regime missions, n = {N}, paper configuration (L = 3, d = 128, 8 heads; "
        "untrained weights: the work does not depend on them). One plan = reset observation + one "
        f"encoding + {N} decoder steps on it. Times are the best of {args.repeats} passes, ms per batch. "
        f"`two_stage` (one mission at a time, same process, mean of a timing before and after): "
        f"{solver_rate['two_stage']:.0f} missions/s; "
        f"`nearest`: {solver_rate['nearest']:.0f} missions/s. Machine: {machine()}; 1-minute load average "
        f"before → after: {args.load_before:.1f} → {os.getloadavg()[0]:.1f} on 2 cores shared with other jobs, so "
        "wall times are inflated and noisy (2 torch threads suffer most: a busy core stalls every parallel "
        "op); CPU ms = process CPU time per batch (1 thread: the closest to a quiet machine). missions/s and "
        "× two_stage use wall time, both measured in this run.",
        "",
        "| encoder | batch | torch threads | observation ms | encode ms | decode ms | total ms | CPU ms "
        "| missions/s | × two_stage |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['encoder']} | {r['batch']} | {r['threads']} | {r['obs']:.1f} | {r['encode']:.1f} | "
            f"{r['decode']:.1f} | {r['total']:.1f} | {r['cpu']:.1f} | {r['rate']:,.0f} | {r['ratio']:.2f} |"
        )
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_subsection("Inference", text)


if __name__ == "__main__":
    main()
