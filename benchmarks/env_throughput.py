"""Environment throughput: the batched ``CoverageRoutingVecEnv`` vs ``DummyVecEnv`` of the single env.

Joint mode, ``n = 20`` areas (paper regime), so one env step decides one area: the rates are
area-steps per second summed over the ``N`` envs, automatic resets (mission generation, geometry,
plans of finished episodes) included. Both sides draw random valid actions from their masks with
the same vectorised sampler, whose cost is included for both (the DummyVecEnv collects its masks
with ``env_method("action_masks")``, as sb3-contrib does). The two are timed in the same run, so
the ratio is the number to read; run it a few times on a shared machine and report the spread.

Usage::

    python benchmarks/env_throughput.py                  # print the table
    python benchmarks/env_throughput.py --write          # also update docs/benchmarks.md
    python benchmarks/env_throughput.py --old 4671114 --rounds 5 --write   # this checkout vs a commit

``--old REV`` compares this checkout with an older commit in one run: the commit is extracted with
``git archive`` into a temporary directory, this script is copied into it, and the two trees are
measured alternately, round by round, each in a fresh interpreter importing its own ``envs`` (the
same measurement code on both sides). It writes ``### Refactor check`` under the section.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv

SECTION = "## Environment throughput"
DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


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


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}, numpy {np.__version__}"
    )


def table(runs: list[list[dict]], load: list[tuple[float, float]]) -> str:
    lines = [
        SECTION,
        "",
        "`python benchmarks/env_throughput.py --write` (joint mode, `n = 20`, paper regime; rates in",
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


def write_section(text: str, path: Path = DOC) -> None:
    """Replace (or append) only this section of ``docs/benchmarks.md`` (its ``###`` subsections stay)."""
    doc = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^### |^## |\Z)", flags=re.M | re.S)
    if pattern.search(doc):
        doc = pattern.sub(lambda _: text + "\n", doc, count=1)
    else:
        doc = doc.rstrip("\n") + "\n\n" + text
    path.write_text(doc.rstrip("\n") + "\n")


# ---------------------------------------------------------------------- this checkout vs an older commit
COMPARE_TITLE = "Refactor check (issue 11)"


def child_rates(sizes: list[int], n_areas: int, seed: int) -> dict[str, float]:
    """Batched rates at ``sizes`` and the single env's rate (a ``DummyVecEnv`` of one), of whatever
    ``envs`` this interpreter imports, per wall second and per CPU second of the process."""
    out = {}
    for label, clock in (("wall", time.perf_counter), ("CPU", time.process_time)):
        for n in sizes:
            out[f"batched N={n}, {label}"] = batched(
                n, n_areas, n_areas * (10 if n >= 256 else 100), seed, clock
            )
        out[f"single env, {label}"] = dummy(1, n_areas, n_areas * 100, seed, clock)
    return out


def export_commit(commit: str, dest: Path) -> Path:
    """Extract ``commit``'s tree into ``dest/src`` (``git archive``; the repository is not changed)
    and put this script into its ``benchmarks/``, so both sides run the same measurement."""
    archive = dest / "src.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "archive", commit], cwd=DOC.parents[1], stdout=fh, check=True)
    src = dest / "src"
    src.mkdir()
    with tarfile.open(archive) as tar:
        tar.extractall(src, filter="data")
    shutil.copy(Path(__file__), src / "benchmarks" / Path(__file__).name)
    return src


def run_child(src: Path, sizes: list[int], n_areas: int, seed: int) -> dict[str, float]:
    """:func:`child_rates` in a fresh interpreter importing the code under ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(src / "benchmarks" / Path(__file__).name), "--child", "--seed", str(seed)]
    cmd += ["--n-areas", str(n_areas), "--sizes", *map(str, sizes)]
    out = subprocess.run(cmd, cwd=src, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"throughput run under {src} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def compare(old: str, sizes: list[int], n_areas: int, rounds: int, seed: int) -> str:
    """Alternate old and new rounds; the markdown of the best round of each, with the load averages."""
    rates: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="rf_env_old_") as tmp:
        old_src = export_commit(old, Path(tmp))
        for r in range(rounds):
            sides = (("old", old_src), ("new", DOC.parents[1]))
            for which, src in sides if r % 2 == 0 else sides[::-1]:  # who goes first alternates too
                rates[which].append(run_child(src, sizes, n_areas, seed + r))
                loads.append(os.getloadavg()[0])
                print(f"round {r}: {which} {rates[which][-1]} (load {loads[-1]:.2f})", flush=True)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    lines = [
        f"`python benchmarks/env_throughput.py --old {old} --rounds {rounds} --write` ({stamp}): env",
        f"area-steps/s (joint mode, n = {n_areas}, paper regime, random valid actions, automatic resets",
        f"included) of commit {old} (before the issue-11 refactor of `envs/`: one cost definition, the",
        "split of `envs/batch.py`, `EnvConfig` validators) against this checkout; each side runs in a fresh",
        "interpreter from its own tree with the same measurement code, alternating round by round (old",
        "first in even rounds, new first in odd ones); the ratio is of the medians over rounds. `wall` rates are per wall-clock second, `CPU` rates per",
        "second of the process's CPU time (`time.process_time`), which leaves out waiting for a core.",
        "1-minute load average during the run: "
        + ", ".join(f"{x:.2f}" for x in loads)
        + " (2 cores shared with other engineers' jobs and a training run: absolute rates are noisy; the",
        "ratio is measured under the same load).",
        "",
        "| area-steps/s | old, each round | new, each round | median old | median new | new / old |",
        "|---|---|---|---:|---:|---:|",
    ]
    for key in rates["old"][0]:
        o = [x[key] for x in rates["old"]]
        n = [x[key] for x in rates["new"]]
        mo, mn = statistics.median(o), statistics.median(n)
        lines.append(
            f"| {key} | {', '.join(f'{v:,.0f}' for v in o)} | {', '.join(f'{v:,.0f}' for v in n)} "
            f"| {mo:,.0f} | {mn:,.0f} | {mn / mo:.2f}× |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 4096])
    parser.add_argument("--n-areas", type=int, default=20)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one episode per measurement (smoke test)")
    parser.add_argument("--write", action="store_true", help=f"write the table to {DOC}")
    parser.add_argument("--old", default=None, help="compare this checkout with that commit (see above)")
    parser.add_argument("--rounds", type=int, default=5, help="alternating old/new rounds of --old")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child_rates(args.sizes, args.n_areas, args.seed)))
        return
    if args.old:
        text = compare(args.old, args.sizes, args.n_areas, args.rounds, args.seed)
        print(text)
        if args.write:
            from policy_common import write_subsection

            write_subsection(COMPARE_TITLE, text, section=SECTION)
            print(f"wrote {DOC}")
        return
    runs, load = [], []
    for r in range(args.runs):
        print(f"run {r + 1}/{args.runs}", flush=True)
        before = os.getloadavg()[0]
        runs.append(measure(args.sizes, args.n_areas, args.seed + r, args.quick))
        load.append((before, os.getloadavg()[0]))
    text = table(runs, load)
    print()
    print(text)
    if args.write:
        write_section(text)
        print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
