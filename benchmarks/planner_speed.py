"""Planner speed with a model (n = 20, paper configuration, 1 thread): this checkout against an older commit.

One REINFORCE model zip (paper configuration, untrained unless ``--model`` is given: the work
does not depend on the weights) is planned with by ``Planner.load(zip)`` of this checkout and of
``--old`` (a ``git archive`` of it run in a subprocess, in the same run), on the same 32
paper-regime missions of 20 areas:

* the episode player's own greedy decode (reset observation + encode + 20 decoder steps), batched
  and one mission at a time, the references the planner is compared with;
* ``Planner.plan(missions)`` greedy, 32 missions in one call, and one mission per call;
* ``decode="symmetry", refine="mode_dp"``, batched and alone.

Figures are ms per mission, best of ``--repeats`` passes. The plans are compared: greedy plans
and unrefined symmetry plans must be identical to the old commit's (refinement changed on
purpose: every candidate is refined now, not only the best, so refined plans can only be cheaper).

    python benchmarks/planner_speed.py --old 5edbcd5 --repeats 3

Writes ``results/planner_speed.md`` and ``### Planner speed`` in the ``## Policy`` section of
``docs/benchmarks.md`` (``--no-write``: print only).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
N = 20
TITLE = "Planner speed"


def make_model(path: Path) -> None:
    """Save an untrained paper-configuration REINFORCE model for missions of ``N`` areas."""
    import torch as th

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    th.manual_seed(0)
    env = CoverageRoutingVecEnv(4, n_areas=N, seed=0)
    REINFORCE("RouteFormerPolicy", env, batch_size=4, epoch_size=8, baseline="exponential", seed=0).save(path)


def measure(model: str, repeats: int, with_player: bool) -> dict:
    """Time the planner of whatever ``rf_sb3`` is importable on :func:`missions` (and dump its plans)."""
    import torch as th

    from envs import make_missions
    from rf_sb3.planner import Planner

    th.set_num_threads(1)
    missions = make_missions("paper", N, 32, seed=2024)
    planner = Planner.load(model)

    out: dict = {"cpu": {}}

    def best(fn, per: int, key: str | None = None) -> float:
        """Best wall-clock ms per mission; with ``key`` also the best CPU-time ms in ``out["cpu"]``."""
        fn()  # warm-up
        times, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        if key is not None:
            out["cpu"][key] = min(cpu) / per * 1e3
        return min(times) / per * 1e3

    if with_player:
        player = planner.backend.player
        out["player_batch"] = best(lambda: player.greedy(missions), len(missions), "player_batch")
    out["greedy_batch"] = best(lambda: planner.plan(missions), len(missions), "greedy_batch")
    plans = planner.plan(missions)
    try:  # one vectorized pass over every plan of the call, as Planner.plan does now
        from envs import plans_waypoints
    except ImportError:  # older commits: one plan at a time, as their Planner.plan did
        out["waypoints"] = best(lambda: [p.waypoints(m) for p, m in zip(plans, missions)], len(missions))
    else:
        out["waypoints"] = best(lambda: plans_waypoints(missions, plans), len(missions))
    alone = missions[:16]
    if with_player:
        out["player_alone"] = best(lambda: [player.greedy([m]) for m in alone], len(alone), "player_alone")
        import rf_sb3.policy.player as player_module  # the same decode through the general step loop

        fast = player_module.fast_decode_applies
        player_module.fast_decode_applies = lambda *args: None
        try:
            out["player_alone_general"] = best(
                lambda: [player.greedy([m]) for m in alone], len(alone), "player_alone_general"
            )
        finally:
            player_module.fast_decode_applies = fast
    out["greedy_alone"] = best(lambda: [planner.plan(m) for m in alone], len(alone), "greedy_alone")
    if with_player:  # where one mission's time goes (CPU ms per mission)
        out["parts_alone"] = alone_parts(player, alone, repeats)
    out["sym_dp_batch"] = best(
        lambda: planner.plan(missions, decode="symmetry", refine="mode_dp"), len(missions), "sym_dp_batch"
    )
    few = missions[:8]
    out["sym_dp_alone"] = best(
        lambda: [planner.plan(m, decode="symmetry", refine="mode_dp") for m in few], len(few), "sym_dp_alone"
    )

    def decisions(plans: list) -> list:
        return [[p.order.tolist(), p.corners.tolist(), p.patterns.tolist(), p.cost] for p in plans]

    out["plans_greedy"] = decisions(planner.plan(missions))
    out["plans_sym"] = decisions(planner.plan(missions, decode="symmetry"))
    out["plans_sym_dp"] = decisions(planner.plan(missions, decode="symmetry", refine="mode_dp"))
    return out


def alone_parts(player, missions: list, repeats: int) -> dict[str, float]:
    """CPU ms per mission of the parts of one mission's greedy decode by the player, one at a time:
    the reset observation, the encoding (with the heads' precomputation) and the decoder steps."""
    import torch as th

    from rf_sb3.policy.player import decode
    from rf_sb3.policy.state import DecodeState

    policy = player.policy
    obs = [player.observe([m]) for m in missions]

    from policy_common import best_cpu_seconds

    def cpu(fn) -> float:
        return best_cpu_seconds(fn, repeats) / len(missions) * 1e3

    with th.inference_mode():
        encs = [policy.encode(o) for o in obs]
        return {
            "reset observation": cpu(lambda: [player.observe([m]) for m in missions]),
            "encoding (3 layers + the heads' precomputation)": cpu(lambda: [policy.encode(o) for o in obs]),
            "20 decoder steps": cpu(
                lambda: [decode(policy, e, DecodeState.from_obs(o), True) for e, o in zip(encs, obs)]
            ),
        }


def run_old(src: Path, model: Path, repeats: int, with_player: bool = False) -> dict:
    """:func:`measure` in a fresh interpreter importing the code under ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1"}
    code = (
        f"import sys, json; sys.path.insert(0, {str(HERE)!r}); from planner_speed import measure; "
        f"print(json.dumps(measure({str(model)!r}, {repeats}, {with_player})))"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=src, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"old planner run failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _verdict(value: float, goal: float) -> str:
    return "met" if value <= goal else "**not met**"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--old", default="5edbcd5")
    parser.add_argument("--model", type=Path, default=None, help="a trained n = 20 model zip")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "planner_speed.md")
    parser.add_argument("--before", default=None, help="also time this commit (e.g. before a round of work)")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from reinforce_throughput import export_commit

    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="rf_planner_") as tmp:
        model = args.model or Path(tmp) / "model.zip"
        if args.model is None:
            make_model(model)
        (Path(tmp) / "old").mkdir()
        old = run_old(export_commit(args.old, Path(tmp) / "old"), model, args.repeats)
        loads.append(os.getloadavg()[0])
        before = None
        if args.before:
            (Path(tmp) / "before").mkdir()
            before = run_old(export_commit(args.before, Path(tmp) / "before"), model, args.repeats, True)
            loads.append(os.getloadavg()[0])
        new = measure(str(model), args.repeats, True)
        loads.append(os.getloadavg()[0])

    def same(key: str) -> int:
        return sum(a[:3] == b[:3] for a, b in zip(old[key], new[key]))

    cheaper = sum(b[3] <= a[3] + 1e-9 for a, b in zip(old["plans_sym_dp"], new["plans_sym_dp"]))
    player = new["player_batch"]
    cpu = new["cpu"]
    rows = [
        ("player's batched greedy decode (32 missions)", None, "player_batch", None),
        ("`Planner.plan`, greedy, 32 missions per call", old["greedy_batch"], "greedy_batch", 1.5 * player),
        ("of which the flight paths (`Plan.waypoints`, envs)", old["waypoints"], "waypoints", None),
        ("player's greedy decode, one mission per call", None, "player_alone", None),
        ("the same through the general step loop (no fast path)", None, "player_alone_general", None),
        ("`Planner.plan`, greedy, one mission per call", old["greedy_alone"], "greedy_alone", 10.0),
        ('`decode="symmetry", refine="mode_dp"`, 32 per call', old["sym_dp_batch"], "sym_dp_batch", 25.0),
        ('`decode="symmetry", refine="mode_dp"`, one per call', old["sym_dp_alone"], "sym_dp_alone", 40.0),
    ]
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    what = "an untrained" if args.model is None else f"the trained `{args.model.name}`"
    lines = [
        f"`python benchmarks/planner_speed.py --old {args.old} --repeats {args.repeats}"
        + (f" --before {args.before}" if args.before else "")
        + f"` ({stamp}): {what} "
        "REINFORCE model zip, paper configuration (L = 3, d = 128, 8 attention heads), 32 paper-regime missions of "
        f"20 areas, 1 torch thread, ms per mission (best of {args.repeats} passes). `old` is commit "
        f"{args.old} (one env per mission, `model.predict` — a full re-encoding — at every decoder step) "
        "run from a `git archive` in a subprocess of the same run; `new` is this checkout (the episode "
        "player: one batch, encode once; the fast decode path's step loop under TorchScript)"
        + (f", `before` commit {args.before} run as `old`" if args.before else "")
        + ". Every plan carries its whole flight path (`info['waypoints']`, "
        "envs' geometry; the same points in both: `old` builds it point by point, plan by plan, `new` "
        "in one vectorized pass over all areas of all plans of the call, `envs.plans_waypoints`). "
        "1-minute load average before, between and "
        f"after: {', '.join(f'{x:.2f}' for x in loads)} (2 cores shared with other jobs).",
        "",
        "`new CPU ms` is the same pass timed by the process's own CPU time: with one torch thread it is "
        "what the wall clock shows on a machine nobody else uses, while the wall-clock columns include "
        "the time the other jobs held the cores; goals are judged on both.",
        "",
        "| what | old ms | "
        + ("before ms | before CPU ms | " if before else "")
        + "new ms | new CPU ms | goal (wall / CPU) | speed-up |",
        "|---|---:|" + ("---:|---:|" if before else "") + "---:|---:|---:|---:|",
    ]

    def ms(value: float | None) -> str:
        return "" if value is None else f"{value:.1f}"

    for name, o, key, goal in rows:
        n_, c_ = new[key], cpu.get(key)
        goal_s = ""
        if goal is not None:
            goal_s = f"≤ {goal:.1f}: {_verdict(n_, goal)}" + (f" / {_verdict(c_, goal)}" if c_ else "")
        speed = "" if o is None else f"{o / n_:.1f}×"
        was = f"{ms(before.get(key))} | {ms(before['cpu'].get(key))} | " if before else ""
        lines.append(f"| {name} | {ms(o)} | {was}{n_:.1f} | {ms(c_)} | {goal_s} | {speed} |")
    lines += [
        "",
        f"Same plans: greedy {same('plans_greedy')}/32 identical to the old commit's, symmetry (no "
        f'refinement) {same("plans_sym")}/32; with `refine="mode_dp"` (now every candidate is refined '
        f"before the best is kept) {cheaper}/32 plans cost the same or less than before and "
        f"{same('plans_sym_dp')}/32 are identical.",
    ]
    if before:
        identical = {
            key: sum(a == b for a, b in zip(before[key], new[key]))
            for key in ("plans_greedy", "plans_sym", "plans_sym_dp")
        }
        lines += [
            "",
            f"Against `before` ({args.before}): greedy {identical['plans_greedy']}/32, symmetry "
            f"{identical['plans_sym']}/32 and symmetry + mode_dp {identical['plans_sym_dp']}/32 plans "
            "identical (order, corners, patterns and cost).",
        ]
    parts = [
        (name, before["parts_alone"][name] if before else None, c) for name, c in new["parts_alone"].items()
    ]
    lines += [
        "",
        "One mission alone, where the player's greedy decode spends its time (CPU ms per mission, "
        "best of the passes, same run):",
        "",
        "| part | " + ("before CPU ms | " if before else "") + "new CPU ms |",
        "|---|" + ("---:|" if before else "") + "---:|",
    ]
    lines += [f"| {name} | " + (f"{ms(b)} | " if before else "") + f"{c:.1f} |" for name, b, c in parts]
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    if not args.no_write:
        from policy_common import write_subsection

        write_subsection(TITLE, text)


if __name__ == "__main__":
    main()
