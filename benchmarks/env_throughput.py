"""Environment throughput: the batched ``CoverageRoutingVecEnv`` vs ``DummyVecEnv`` of the single env.

Joint mode, ``n = 20`` areas (paper regime), so one env step decides one area: the rates are
area-steps per second summed over the ``N`` envs, automatic resets (mission generation, geometry,
plans of finished episodes) included. Both sides draw random valid actions from their masks with
the same vectorised sampler, whose cost is included for both (the DummyVecEnv collects its masks
with ``env_method("action_masks")``, as sb3-contrib does). The two are timed in the same run, so
the ratio is the number to read; run it a few times on a shared machine and report the spread.

Usage::

    python benchmarks/env_throughput.py --out results/env_throughput   # env_throughput.md + .csv

The CSV has one row per run and ``N``: ``run, N, batched, dummy, ratio`` (area-steps/s).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_common import machine, write_csv, write_report

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv


def sample_actions(masks: np.ndarray, nvec: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random valid index per head from flat ``[area | corner | pattern]`` masks.

    :param masks: ``(N, sum(nvec))`` bool
    :return: ``(N, len(nvec))`` int64
    """
    out = np.empty((masks.shape[0], len(nvec)), dtype=np.int64)
    start = 0
    for h, size in enumerate(nvec):
        part = masks[:, start : start + size]
        out[:, h] = (rng.random(part.shape, dtype=np.float32) + part).argmax(axis=1)  # valid: [1, 2)
        start += size
    return out


def rate(
    step: Callable[[], None],
    n_envs: int,
    steps: int,
    warmup: int,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Area-steps per second over ``steps`` calls of ``step`` (after ``warmup`` calls).

    :param clock: ``time.perf_counter`` (wall time) or ``time.process_time`` (this process's CPU
        time: on a loaded machine it leaves out the time spent waiting for a core)
    """
    for _ in range(warmup):
        step()
    t0 = clock()
    for _ in range(steps):
        step()
    return n_envs * steps / (clock() - t0)


def batched(
    n_envs: int, n_areas: int, steps: int, seed: int, clock: Callable[[], float] = time.perf_counter
) -> float:
    env = CoverageRoutingVecEnv(n_envs, n_areas=n_areas, seed=seed)
    env.reset()
    rng, nvec = np.random.default_rng(seed), env.action_space.nvec

    def step() -> None:
        env.step(sample_actions(env.action_masks(), nvec, rng))

    return rate(step, n_envs, steps, warmup=n_areas, clock=clock)


def dummy(
    n_envs: int, n_areas: int, steps: int, seed: int, clock: Callable[[], float] = time.perf_counter
) -> float:
    env = DummyVecEnv([lambda: CoverageRoutingEnv(n_areas=n_areas)] * n_envs)
    env.seed(seed)
    env.reset()
    rng, nvec = np.random.default_rng(seed), env.action_space.nvec

    def step() -> None:
        env.step(sample_actions(np.stack(env.env_method("action_masks")), nvec, rng))

    return rate(step, n_envs, steps, warmup=2, clock=clock)


def measure(sizes: list[int], n_areas: int, seed: int, quick: bool) -> list[dict]:
    rows = []
    for n_envs in sizes:
        # whole episodes (resets included); DummyVecEnv at large N is slow: fewer steps, it is a rate
        b_steps = n_areas * (10 if n_envs >= 256 else 100)
        d_steps = n_areas * (1 if n_envs >= 256 else 20)
        if quick:
            b_steps, d_steps = n_areas, n_areas
        b = batched(n_envs, n_areas, b_steps, seed)
        d = dummy(n_envs, n_areas, d_steps, seed)
        rows.append({"N": n_envs, "batched": b, "dummy": d, "ratio": b / d})
        print(
            f"N={n_envs:5d}  batched {b:12,.0f}/s  DummyVecEnv {d:10,.0f}/s  ratio {b / d:7.1f}x", flush=True
        )
    return rows


def table(runs: list[list[dict]], load: list[tuple[float, float]]) -> str:
    lines = [
        "`python benchmarks/env_throughput.py` (joint mode, `n = 20`, paper regime; rates in",
        "area-steps/s summed over the `N` envs, automatic resets included: mission generation, geometry,",
        "`Plan` and `Mission` objects of finished episodes; random valid actions from the masks with the",
        "same vectorised sampler on both sides, its cost included). Batched = `CoverageRoutingVecEnv(N)`,",
        "Dummy = `DummyVecEnv` of `N` `CoverageRoutingEnv`. Both timed in the same run; "
        f"{len(runs)} runs, median [min – max].",
        "",
        "| N | batched VecEnv (area-steps/s) | DummyVecEnv (area-steps/s) | ratio |",
        "|---:|---:|---:|---:|",
    ]

    def cell(values: list[float], fmt: str) -> str:
        return f"{statistics.median(values):{fmt}} [{min(values):{fmt}} – {max(values):{fmt}}]"

    for i, row in enumerate(runs[0]):
        col = {k: [run[i][k] for run in runs] for k in ("batched", "dummy", "ratio")}
        lines.append(
            f"| {row['N']} | {cell(col['batched'], ',.0f')} | {cell(col['dummy'], ',.0f')} "
            f"| {cell(col['ratio'], '.0f')}× |"
        )
    loads = ", ".join(f"{a:.1f}→{b:.1f}" for a, b in load)
    lines += [
        "",
        f"Machine: {machine()}. 1-minute load average before→after each run: {loads}",
        "(a load above about 1 means other jobs shared the 2 cores: absolute rates move between runs;",
        "the ratio is measured within a run).",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 4096])
    parser.add_argument("--n-areas", type=int, default=20)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one episode per measurement (smoke test)")
    parser.add_argument("--out", type=Path, default=Path("results/env_throughput"), help="output folder")
    args = parser.parse_args()
    runs, load = [], []
    for r in range(args.runs):
        print(f"run {r + 1}/{args.runs}", flush=True)
        before = os.getloadavg()[0]
        runs.append(measure(args.sizes, args.n_areas, args.seed + r, args.quick))
        load.append((before, os.getloadavg()[0]))
    print()
    write_report(table(runs, load), args.out / "env_throughput.md")
    write_csv(
        [{"run": r, **row} for r, run in enumerate(runs) for row in run], args.out / "env_throughput.csv"
    )


if __name__ == "__main__":
    main()
