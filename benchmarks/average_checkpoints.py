"""Average the policy weights of several checkpoints of one run into a new checkpoint (run by hand).

    python benchmarks/average_checkpoints.py runs/a/checkpoints/imitation_*_steps.zip --out runs/a/avg.zip

The checkpoints must hold the same policy architecture (same ``policy_kwargs`` and parameter
shapes). Every floating-point tensor of the policy's ``state_dict`` (weights, biases, BatchNorm
running means and variances) becomes the mean over the checkpoints; integer tensors (BatchNorm's
``num_batches_tracked``) take the last checkpoint's value. Everything else (optimizer state,
counters, label position, RNG state) is the **last** checkpoint's, so the result loads, plans,
exports (``benchmarks/export_model.py``) and resumes like it. Averaging the late checkpoints of a
run at a small learning rate is the "stochastic weight averaging" of Izmailov et al. (2018);
``--weights`` makes it a weighted mean (normalized to sum 1): two checkpoints of one warm start,
the starting weights and a fine-tuned checkpoint, with ``--weights 1,2`` are the interpolation
``θ0 + 2/3 (θ1 − θ0)`` of "WiSE-FT" (Wortsman et al., 2022). Whether any of it helps is measured
like any candidate, on the validation set (``benchmarks/select_checkpoint.py``). The output is
written atomically; nothing is left behind on an error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def average_state_dicts(states: list[dict], names: list[str], weights: list[float] | None = None) -> dict:
    """The (weighted) mean of each floating-point tensor over ``states``; other tensors from the last.

    :param states: policy ``state_dict``s of the same architecture
    :param names: the checkpoints' names, for the error messages
    :param weights: one non-negative weight per state, not all zero (normalized); ``None``: equal
    :raises ValueError: a key or a shape differs between two checkpoints, or bad weights
    """
    import torch as th

    if weights is None:
        weights = [1.0] * len(states)
    if len(weights) != len(states):
        raise ValueError(f"{len(weights)} weights for {len(states)} checkpoints")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise ValueError(f"weights must be >= 0 and not all 0, got {weights}")
    w = th.tensor(weights, dtype=th.float64) / sum(weights)

    first = states[0]
    for state, name in zip(states[1:], names[1:]):
        if state.keys() != first.keys():
            diff = sorted(set(state) ^ set(first))
            raise ValueError(f"{name}: its policy has other parameters than {names[0]}'s: {diff[:5]}")
        for key, value in state.items():
            if value.shape != first[key].shape:
                raise ValueError(
                    f"{name}: {key} has shape {tuple(value.shape)}, {names[0]} {tuple(first[key].shape)}"
                )
    out = {}
    for key, last in states[-1].items():
        if last.is_floating_point():
            stacked = th.stack([s[key].double() for s in states])
            out[key] = th.tensordot(w, stacked, dims=1).to(last.dtype)
        else:
            out[key] = last.clone()
    return out


def _weights(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--weights {text!r}: expected numbers separated by commas"
        ) from None


def main(argv: list[str] | None = None) -> int:
    from rf_sb3.io.atomic import save_model_atomic
    from rf_sb3.policy_backend import load_model

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+", type=Path, help="checkpoint zips of one run, oldest first")
    p.add_argument("--out", type=Path, required=True, help="the averaged checkpoint zip to write")
    p.add_argument("--weights", type=_weights, default=None, help="comma-separated, one per checkpoint")
    args = p.parse_args(argv)
    if len(args.checkpoints) < 2:
        raise SystemExit("average_checkpoints: give at least two checkpoints")
    for path in args.checkpoints:
        if not path.is_file():
            raise SystemExit(f"average_checkpoints: {path} does not exist")
    # checkpoints of your own runs, loaded trusted (SB3 unpickles them; docs/security.md)
    models = [load_model(path, device="cpu", trusted=True) for path in args.checkpoints]
    names = [path.name for path in args.checkpoints]
    try:
        averaged = average_state_dicts([m.policy.state_dict() for m in models], names, args.weights)
    except ValueError as exc:
        raise SystemExit(f"average_checkpoints: {exc}") from exc
    last = models[-1]
    last.policy.load_state_dict(averaged)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_model_atomic(last, args.out)
    how = (
        "mean"
        if args.weights is None
        else f"weighted mean (weights {', '.join(f'{w:g}' for w in args.weights)})"
    )
    print(f"wrote {args.out}: the {how} policy of {len(models)} checkpoints ({', '.join(names)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
