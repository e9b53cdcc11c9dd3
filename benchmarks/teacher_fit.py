"""How well imitation models fit their teacher: teacher-forced negative log-likelihood per decision
on labels they trained on and on fresh labels (run by hand).

    python benchmarks/teacher_fit.py --train-labels runs/edge/labels_16k.npz \\
        --fresh-labels runs/edge/labels_more.npz --count 1024 \\
        --model shipped=rf_sb3/models/dense.zip --model center=runs/edge/center/final.zip \\
        --model corners=runs/edge/corners/final.zip

Each model is loaded with :func:`rf_sb3.policy_backend.load_model` (a checkpoint or a weights-only
zip) and scores the first ``--count`` plans of each label file as they are (no tour rotation) in
evaluation mode, with the episode options the model was trained with (e.g. solved heads: then
only the order decisions have a probability). A training NLL well below the fresh one means the
model memorises its labels; equal ones mean it fits what it can. Writes ``--out`` (markdown) and,
with ``--docs``, the ``### Fit to the teacher`` subsection of that file's ``## Diagnostics``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def nll_per_decision(model: object, path: Path, count: int, batch: int = 128) -> float:
    """Mean teacher-forced NLL per decision of the first ``count`` plans of label file ``path``."""
    import torch as th

    from rf_sb3.algos.labels import load_labels
    from rf_sb3.policy import EpisodePlayer

    labels, sweep_width, cost_model = load_labels(path)
    kwargs = dict(getattr(model, "env_kwargs", None) or getattr(model, "episode_kwargs", None) or {})
    kwargs.setdefault("cost_model", cost_model)
    player = EpisodePlayer(model.policy, **kwargs)  # type: ignore[attr-defined]
    model.policy.set_training_mode(False)  # type: ignore[attr-defined]
    total, decisions = 0.0, 0
    with th.no_grad():
        for s in range(0, min(count, len(labels)), batch):
            part = labels.select(th.arange(s, min(s + batch, count)).numpy())
            obs = player.observe(part.missions(sweep_width))
            ep = player.play(obs, actions=th.as_tensor(part.actions(), device=model.policy.device))  # type: ignore[attr-defined]
            total += float(-ep.log_prob.sum())
            decisions += part.order.size
    return total / decisions


def main(argv: list[str] | None = None) -> int:
    import torch as th

    from rf_sb3.benchmarking.docs_section import write_subsection
    from rf_sb3.policy_backend import load_model

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train-labels", type=Path, required=True)
    p.add_argument("--fresh-labels", type=Path, required=True)
    p.add_argument("--count", type=int, default=1024)
    p.add_argument("--model", action="append", required=True, help="LABEL=PATH (repeatable)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "teacher_fit.md")
    p.add_argument("--docs", type=Path, default=None)
    args = p.parse_args(argv)
    th.set_num_threads(1)
    specs = []
    for spec in args.model:
        label, sep, path = spec.partition("=")
        if not sep or not Path(path).is_file():
            raise SystemExit(f"teacher_fit: --model {spec!r} must be LABEL=PATH of an existing zip")
        specs.append((label, Path(path)))
    load0 = os.getloadavg()[0]
    rows = []
    for label, path in specs:
        model = load_model(path, trusted=True)  # your own checkpoints (docs/security.md)
        tr = nll_per_decision(model, args.train_labels, args.count)
        fr = nll_per_decision(model, args.fresh_labels, args.count)
        rows.append(f"| {label} (`{path.name}`) | {tr:.4f} | {fr:.4f} | {fr - tr:+.4f} |")
    text = "\n".join(
        [
            f"`python benchmarks/teacher_fit.py --count {args.count} ...` "
            f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load0:.1f} → {os.getloadavg()[0]:.1f}): "
            f"teacher-forced NLL per decision (nats, evaluation mode, no tour rotation) of the first "
            f"{args.count} plans of the training label file `{args.train_labels.name}` and of the fresh "
            f"label file `{args.fresh_labels.name}`.",
            "",
            "| model | NLL, training labels | NLL, fresh labels | fresh − training |",
            "|---|---:|---:|---:|",
            *rows,
        ]
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    if args.docs is not None:
        write_subsection(args.docs, "Fit to the teacher", text, section="## Diagnostics")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
