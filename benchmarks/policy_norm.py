"""Which encoder normalization to ship: generalization to larger n and batch-1 consistency.

Trains one MaskablePPO model per normalization (``batch``: BatchNorm with running statistics in
eval; ``batch_stats``: BatchNorm with batch statistics always; ``layer``: LayerNorm) with the same
budget, seed and settings on n = ``--n``, then for each model (and the ``batch`` model evaluated
with batch statistics too) reports

* the greedy mean cost on the fixed sets ``paper_n10``, ``paper_n20``, ``paper_n50`` (a policy
  trained at one n evaluated at others: no weight depends on n), decoded in batches of 256;
* batch-1 consistency: the share of missions whose greedy plan decoded alone equals the plan decoded
  inside the batch of 256, and the mean |cost difference|.

Writes ``### Normalization`` of the ``## Policy`` section of ``docs/benchmarks.md``.

    nohup python benchmarks/policy_norm.py --steps 40000 > logs/policy_norm.log 2>&1 &
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
from policy_common import greedy_costs, machine, write_subsection
from policy_learning import PPO_DEFAULTS, train

from rf_sb3.benchmarking import eval_set
from rf_sb3.policy import RouteFormerPolicy
from rf_sb3.policy.norm import MaskedBatchNorm
from rf_sb3.solvers import solve

SETS = ("paper_n10", "paper_n20", "paper_n50")


def use_batch_statistics(policy: RouteFormerPolicy) -> RouteFormerPolicy:
    """Make every BatchNorm of ``policy`` normalize with batch statistics in eval mode too (in place)."""
    for m in policy.modules():
        if isinstance(m, MaskedBatchNorm):
            m.track_running_stats = False
    return policy


def evaluate(policy: RouteFormerPolicy, count: int, consistency: int) -> dict:
    row: dict = {}
    for name in SETS:
        missions = eval_set(name).missions(count)
        p = policy.with_max_areas(missions[0].n_areas)
        if not any(m.track_running_stats for m in policy.modules() if isinstance(m, MaskedBatchNorm)):
            use_batch_statistics(p)
        batched = greedy_costs(p, missions, batch=256)
        row[name] = float(batched.mean())
        if name == "paper_n20":
            alone = greedy_costs(p, missions[:consistency], batch=1)
            diff = np.abs(alone - batched[:consistency])
            row["same_plan"] = float((diff < 1e-6).mean())
            row["mean_abs_diff"] = float(diff.mean())
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--eval-every", type=int, default=20_000)
    ap.add_argument("--count", type=int, default=256, help="missions per evaluation set")
    ap.add_argument("--consistency", type=int, default=64, help="missions decoded alone (batch 1)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--norms", nargs="+", default=["batch", "batch_stats", "layer"])
    ap.add_argument("--out", type=Path, default=Path("runs/policy_norm"))
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    th.set_num_threads(args.threads)

    val = eval_set(f"paper_n{args.n}").missions(args.count)
    label = {
        "batch": "BatchNorm, running stats",
        "batch_stats": "BatchNorm, batch stats",
        "layer": "LayerNorm",
    }
    rows = []
    for seed in args.seeds:
        for norm in args.norms:
            out = args.out / norm if seed == 0 else args.out / f"seed{seed}" / norm
            model = train(out, args.n, args.steps, {"norm": norm}, val, args.eval_every, seed, args.resume)
            policy = model.policy
            rows.append(
                {
                    "model": f"`{norm}`",
                    "seed": seed,
                    "eval": label[norm],
                    **evaluate(policy, args.count, args.consistency),
                }
            )
            print(rows[-1], flush=True)
            if norm == "batch":
                use_batch_statistics(policy)
                rows.append(
                    {
                        "model": "`batch`",
                        "seed": seed,
                        "eval": label["batch_stats"],
                        **evaluate(policy, args.count, args.consistency),
                    }
                )
                print(rows[-1], flush=True)
    refs = {
        method: {
            name: float(np.mean([solve(m, method).cost for m in eval_set(name).missions(args.count)]))
            for name in SETS
        }
        for method in ("nearest", "two_stage")
    }
    lines = [
        f"One MaskablePPO model per normalization and seed (seeds {args.seeds}), same settings ({PPO_DEFAULTS}), trained on "
        f"paper-regime n = {args.n} for {args.steps:,} env steps each ({machine()}). Greedy mean cost on the "
        f"first {args.count} missions of each fixed set, decoded in batches of 256; batch-1 consistency "
        f"on the first {args.consistency} missions of `paper_n20` decoded alone vs inside the batch. "
        "`python benchmarks/policy_norm.py` (add `--resume` to re-evaluate saved models).",
        "",
        "| trained with | seed | evaluated with | paper_n10 | paper_n20 | paper_n50 | same plan at batch 1 "
        "| mean abs. cost diff at batch 1 |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['seed']} | {r['eval']} | {r['paper_n10']:.4f} | {r['paper_n20']:.4f} | {r['paper_n50']:.4f} | "
            f"{r['same_plan'] * 100:.0f} % | {r['mean_abs_diff']:.4f} |"
        )
    for method, ref in refs.items():
        lines.append(
            f"| `{method}` solver (reference) | - | - | {ref['paper_n10']:.4f} | {ref['paper_n20']:.4f} | "
            f"{ref['paper_n50']:.4f} | - | - |"
        )
    consistent = [r for r in rows if r["same_plan"] == 1.0]
    score = {
        m: float(np.mean([r[n] / refs["two_stage"][n] for r in consistent if r["model"] == m for n in SETS]))
        for m in dict.fromkeys(r["model"] for r in consistent)
    }
    pick = min(score, key=score.get)
    lines += [
        "",
        f"Rule: among the variants whose batch-1 plans equal their batched plans, the lowest mean of "
        f"cost / two_stage over the three sets and the seeds. Here: {pick} "
        f"({', '.join(f'{k}: {v:.3f}' for k, v in score.items())}). Few seeds and a short budget, so a "
        "measurement, not a proof; batch statistics (in either training variant) make a mission's plan depend "
        "on the other missions of its batch, which onboard batch-1 planning cannot accept.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_subsection("Normalization", text)


if __name__ == "__main__":
    main()
