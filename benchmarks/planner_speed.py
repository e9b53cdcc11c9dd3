"""Planner speed at n = 20 (1 torch thread): the learned planner's decodes, batched and alone.

A model (default: the shipped ``paper``; ``--model`` takes a name or a zip, ``--untrained`` an
untrained paper-configuration REINFORCE model: the work does not depend on the weights) plans the
same 32 paper-regime missions of 20 areas:

* the episode player's own greedy decode (reset observation + encode + 20 decoder steps), batched
  and one mission at a time, the references the planner is compared with;
* ``Planner.plan(missions)`` greedy, 32 missions in one call, and one mission per call;
* ``decode="symmetry", refine="mode_dp"``, batched and alone.

Figures are ms per mission, best of ``--repeats`` passes, wall clock and process CPU time.

    python benchmarks/planner_speed.py --out results/planner_speed    # planner_speed.md + .csv
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_common import best_cpu_seconds, write_csv, write_report  # noqa: E402

ROOT = HERE.parent
N = 20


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

    def cpu(fn) -> float:
        return best_cpu_seconds(fn, repeats) / len(missions) * 1e3

    with th.inference_mode():
        encs = [policy.encode(o) for o in obs]
        return {
            "reset observation": cpu(lambda: [player.observe([m]) for m in missions]),
            "encoding (encoder layers + the heads' precomputation)": cpu(
                lambda: [policy.encode(o) for o in obs]
            ),
            "20 decoder steps": cpu(
                lambda: [decode(policy, e, DecodeState.from_obs(o), True) for e, o in zip(encs, obs)]
            ),
        }


def _verdict(value: float, goal: float) -> str:
    return "met" if value <= goal else "**not met**"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="paper", help="a shipped model name or a model zip")
    parser.add_argument("--untrained", action="store_true", help="an untrained paper-configuration model")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "planner_speed", help="output folder")
    args = parser.parse_args()
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="rf_planner_") as tmp:
        model = str(args.model)
        if args.untrained:
            model = str(Path(tmp) / "model.zip")
            make_model(Path(model))
        new = measure(model, args.repeats, True)
    loads.append(os.getloadavg()[0])
    player = new["player_batch"]
    cpu = new["cpu"]
    rows = [
        ("player's batched greedy decode (32 missions)", "player_batch", None),
        ("`Planner.plan`, greedy, 32 missions per call", "greedy_batch", 1.5 * player),
        ("of which the flight paths (`envs.plans_waypoints`)", "waypoints", None),
        ("player's greedy decode, one mission per call", "player_alone", None),
        ("the same through the general step loop (no fast path)", "player_alone_general", None),
        ("`Planner.plan`, greedy, one mission per call", "greedy_alone", 10.0),
        ('`decode="symmetry", refine="mode_dp"`, 32 per call', "sym_dp_batch", 25.0),
        ('`decode="symmetry", refine="mode_dp"`, one per call', "sym_dp_alone", 40.0),
    ]
    what = "an untrained paper-configuration model" if args.untrained else f"the model `{args.model}`"
    lines = [
        f"`python benchmarks/planner_speed.py --repeats {args.repeats}"
        + (" --untrained" if args.untrained else f" --model {args.model}")
        + f"`: {what}, 32 paper-regime missions of 20 areas, 1 torch thread, ms per mission (best of "
        f"{args.repeats} passes; every plan carries its flight path). 1-minute load average before and "
        f"after: {', '.join(f'{x:.2f}' for x in loads)}.",
        "",
        "| what | wall ms | CPU ms | goal (wall / CPU) |",
        "|---|---:|---:|---:|",
    ]
    csv_rows = []
    for name, key, goal in rows:
        wall, c_ = new[key], cpu.get(key)
        goal_s = ""
        if goal is not None:
            goal_s = f"≤ {goal:.1f}: {_verdict(wall, goal)}" + (f" / {_verdict(c_, goal)}" if c_ else "")
        lines.append(f"| {name} | {wall:.1f} | {'' if c_ is None else f'{c_:.1f}'} | {goal_s} |")
        csv_rows.append({"what": key, "wall_ms": wall, "cpu_ms": c_, "goal_ms": goal})
    lines += [
        "",
        "One mission alone, where the player's greedy decode spends its time (CPU ms per mission):",
        "",
        "| part | CPU ms |",
        "|---|---:|",
        *(f"| {name} | {c:.1f} |" for name, c in new["parts_alone"].items()),
    ]
    csv_rows += [
        {"what": name, "wall_ms": None, "cpu_ms": c, "goal_ms": None}
        for name, c in new["parts_alone"].items()
    ]
    write_report("\n".join(lines), args.out / "planner_speed.md")
    write_csv(csv_rows, args.out / "planner_speed.csv")


if __name__ == "__main__":
    main()
