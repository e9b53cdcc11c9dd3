"""What solved heads cost in a REINFORCE update: the mode DP's share of a training episode.

    python benchmarks/solved_heads_overhead.py --n 20 --batch 128 --rounds 3

One process, 1 torch thread, the paper's policy (L = 3, d = 128, 8 attention heads, untrained),
``--batch`` paper-regime missions of ``--n`` areas. Per round, alternating, each timed
``--updates`` times after a warm-up: a training episode with learned heads (sampled, log-probs
with autograd, backward) and the same with ``solved_heads=("start", "pattern")`` (the policy
decodes the placeholder 0 for them, the mode DP solves each order), and the DP alone
(:func:`rf_sb3.policy.solved.solve_modes` on the sampled episode); then planning the same
missions with the :class:`~rf_sb3.planner.Planner` (batched, greedy and greedy + ``mode_dp``) with
the same weights as a learned-heads and as a solved-heads model. The best round of each is kept;
the 1-minute load average of each round is written beside the figures (shared cores).
Writes ``results/solved_heads_overhead.md`` and the subsection of ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TITLE = "Solved heads: the mode DP's share of a training episode"
SECTION = "## REINFORCE"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", type=Path, default=REPO / "results" / "solved_heads_overhead.md")
    p.add_argument("--doc", type=Path, default=REPO / "docs" / "benchmarks.md")
    args = p.parse_args(argv)

    import torch as th

    import envs
    from rf_sb3.benchmarking.docs_section import write_subsection
    from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
    from rf_sb3.policy.observation import action_space, observation_space
    from rf_sb3.policy.solved import solve_modes

    th.set_num_threads(1)
    th.manual_seed(0)
    policy = RouteFormerPolicy(
        observation_space(args.n),
        action_space(args.n),
        lambda _: 1e-4,
        n_layers=3,
        embed_dim=128,
        n_attention_heads=8,
    )
    policy.set_training_mode(True)
    missions = envs.make_missions("paper", args.n, args.batch, seed=11)
    players = {
        "learned": EpisodePlayer(policy),
        "solved": EpisodePlayer(policy, solved_heads=("start", "pattern")),
    }
    obs = {k: pl.observe(missions) for k, pl in players.items()}

    def episode(kind: str) -> object:
        ep = players[kind].play(obs[kind])
        (ep.costs.detach() * ep.log_prob).mean().backward()
        policy.zero_grad(set_to_none=True)
        return ep

    with th.no_grad():
        sampled = players["solved"].play(obs["solved"])

    def dp_only() -> None:
        solve_modes(sampled.encoding.mission, sampled.actions, sampled.live, "transit", ("start", "pattern"))

    from rf_sb3.models.registry import ModelInfo
    from rf_sb3.models.weights import WeightsOnlyModel
    from rf_sb3.planner import Planner
    from rf_sb3.policy_backend import SB3PolicyBackend

    model = WeightsOnlyModel(policy, ModelInfo(name="benchmark"))
    planners = {
        kind: Planner(backend=SB3PolicyBackend(model, env_kwargs=kw))
        for kind, kw in (("learned", {}), ("solved", {"solved_heads": ["start", "pattern"]}))
    }
    policy.set_training_mode(True)  # the backends set eval mode; the training episodes need train mode

    def plan(kind: str, refine: str | None) -> None:
        policy.set_training_mode(False)
        try:
            planners[kind].plan(missions, refine=refine)
        finally:
            policy.set_training_mode(True)

    jobs = {
        "learned": lambda: episode("learned"),
        "solved": lambda: episode("solved"),
        "dp": dp_only,
        "plan learned": lambda: plan("learned", None),
        "plan learned+dp": lambda: plan("learned", "mode_dp"),
        "plan solved": lambda: plan("solved", None),
    }
    best = {k: float("inf") for k in jobs}
    loads = []
    for job in jobs.values():  # warm-up (numba compile, allocator)
        job()
    for _ in range(args.rounds):
        loads.append(os.getloadavg()[0])
        for name, job in jobs.items():
            t0 = time.perf_counter()
            for _ in range(args.updates):
                job()
            best[name] = min(best[name], (time.perf_counter() - t0) / args.updates)
    loads.append(os.getloadavg()[0])
    ms = {k: 1e3 * v for k, v in best.items()}
    body = "\n".join(
        [
            f"`python benchmarks/solved_heads_overhead.py --n {args.n} --batch {args.batch} --updates "
            f"{args.updates} --rounds {args.rounds}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}): "
            f"one training episode of {args.batch} paper-regime missions of {args.n} areas (sampled, "
            "log-probabilities with autograd, backward; paper policy, untrained, 1 torch thread), best of "
            f"{args.rounds} rounds of {args.updates}, all measured alternately in one process. 1-minute "
            f"load average per round: {', '.join(f'{x:.2f}' for x in loads)} (2 shared cores: absolute "
            "times are inflated by other jobs; the ratios are measured under the same load).",
            "",
            "| what | ms per batch | vs learned heads |",
            "|---|---:|---:|",
            f"| training episode, learned heads | {ms['learned']:.0f} | 1.00 |",
            f'| training episode, `solved_heads=("start", "pattern")` | {ms["solved"]:.0f} | '
            f"{ms['solved'] / ms['learned']:.2f} |",
            f"| the mode DP alone (`solve_modes` on a sampled episode, numba, CPU) | {ms['dp']:.1f} | {ms['dp'] / ms['learned']:.3f} |",
            "",
            f"Planning the same {args.batch} missions with the same weights (`Planner.plan`, batched, eval mode):",
            "",
            "| model | ms per mission | vs learned greedy + mode_dp |",
            "|---|---:|---:|",
            f"| learned heads, greedy | {ms['plan learned'] / args.batch:.2f} | "
            f"{ms['plan learned'] / ms['plan learned+dp']:.2f} |",
            f"| learned heads, greedy + `mode_dp` | {ms['plan learned+dp'] / args.batch:.2f} | 1.00 |",
            f"| solved heads, greedy (the exact modes included) | {ms['plan solved'] / args.batch:.2f} | "
            f"{ms['plan solved'] / ms['plan learned+dp']:.2f} |",
            "",
            "With solved heads the policy still evaluates only the area head's distribution at each step "
            "(the solved heads' masks allow one value, so their decoders are skipped), and the DP runs once "
            "per finished episode.",
        ]
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(f"### {TITLE}\n\n{body}\n")
    write_subsection(args.doc, TITLE, body, SECTION)
    print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
