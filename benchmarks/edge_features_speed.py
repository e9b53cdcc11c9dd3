"""Planner speed with the encoder's two edge-feature sets (``edge_features="center"`` | ``"corners"``).

    python benchmarks/edge_features_speed.py --missions 64 --rounds 3

The shipped ``dense`` model (center distance only) against the same weights widened to the
``"corners"`` features (column 0 of the edge embedding copied, the 16 corner-distance columns
zero: :func:`rf_sb3.algos.warm_start.widen_edge_embed`), so both plan the same missions to float
rounding and differ only in the work of the features. Each round times, alternately, both
models' batched ``Planner.plan`` (one batch of ``--missions`` dense missions, seed 5230: neither a
validation nor an evaluation seed) greedy and with 8 symmetries + mode_dp; the best round per row
counts. Writes ``results/edge_features_speed.md`` and the ``### Planner speed`` subsection of
``docs/dense_edge_features.md``, with the 1-minute load average (the cores are shared).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from rf_sb3.models.weights import WeightsOnlyModel

ROOT = Path(__file__).resolve().parents[1]
DECODES = {"greedy": {"decode": "greedy"}, "symmetry + mode_dp": {"decode": "symmetry", "refine": "mode_dp"}}


def corners_model(center: WeightsOnlyModel) -> WeightsOnlyModel:
    """``center``'s weights in a ``"corners"`` policy (new edge-embedding columns zero)."""
    from rf_sb3.algos.warm_start import EDGE_EMBED_KEY, widen_edge_embed

    policy = center.policy
    wide = type(policy)(**{**policy._get_constructor_parameters(), "edge_features": "corners"})
    state = policy.state_dict()
    state[EDGE_EMBED_KEY] = widen_edge_embed(wide.state_dict()[EDGE_EMBED_KEY], state[EDGE_EMBED_KEY])
    wide.load_state_dict(state)
    wide.set_training_mode(False)
    return WeightsOnlyModel(wide, center.info)


def main(argv: list[str] | None = None) -> int:
    import torch as th

    import envs
    from rf_sb3 import Planner
    from rf_sb3.benchmarking.docs_section import write_subsection
    from rf_sb3.policy_backend import SB3PolicyBackend, load_model

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--missions", type=int, default=64)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "edge_features_speed.md")
    p.add_argument("--docs", type=Path, default=ROOT / "docs" / "dense_edge_features.md")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    center = load_model("dense")
    models = {"center": center, "corners": corners_model(center)}
    planners = {k: Planner(backend=SB3PolicyBackend(m, env_kwargs=m.env_kwargs)) for k, m in models.items()}
    missions = envs.make_missions("dense", 20, args.missions, seed=5230)
    loads = [os.getloadavg()[0]]
    best: dict[tuple[str, str], float] = {}
    costs: dict[tuple[str, str], np.ndarray] = {}
    for planner in planners.values():  # warm-up (TorchScript, allocations), untimed
        planner.plan(missions[:8], decode="greedy")
    for _ in range(args.rounds):
        for label, opts in DECODES.items():
            for k, planner in planners.items():
                t0 = time.perf_counter()
                plans = planner.plan(missions, **opts)
                ms = (time.perf_counter() - t0) / len(missions) * 1e3
                best[(k, label)] = min(ms, best.get((k, label), float("inf")))
                costs[(k, label)] = np.array([pl.cost for pl in plans])
        loads.append(os.getloadavg()[0])
    rows = []
    for label in DECODES:
        base = best[("center", label)]
        diff = np.abs(costs[("corners", label)] / costs[("center", label)] - 1).max()
        for k in planners:
            rows.append(
                f"| {label} | `{k}` | {best[(k, label)]:.2f} | {best[(k, label)] / base:.2f}× | "
                + (f"{diff:.1e} |" if k == "corners" else "— |")
            )
    text = "\n".join(
        [
            f"`python benchmarks/edge_features_speed.py --missions {args.missions} --rounds {args.rounds}` "
            f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}): the shipped `dense` model and the same "
            'weights widened to `edge_features="corners"` (new columns zero, so the plans agree to float '
            f"rounding: the last column), one batch of {args.missions} dense missions (n = 20, seed 5230) "
            f"per call, best of {args.rounds} alternating rounds, CPU, 1 torch thread. 2 shared cores: "
            "1-minute load average " + ", ".join(f"{x:.2f}" for x in loads) + " (absolute times are "
            "inflated and noisy; the ratios are measured under the same load).",
            "",
            "| decode | edge features | ms / mission | ratio to `center` | max relative cost difference |",
            "|---|---|---:|---:|---:|",
            *rows,
        ]
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    write_subsection(args.docs, "Planner speed", text, section="## Speed")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
