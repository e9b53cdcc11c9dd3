"""Training recipes side by side on CPU: the gap of each against CPU-minutes (run by hand).

    python benchmarks/recipe_study.py train --minutes 20 --parallel 2      # background, ~1 h for 6 recipes
    python benchmarks/recipe_study.py evaluate                             # every checkpoint on validation
    python benchmarks/recipe_study.py report                               # report.md + curve PNG

Each recipe is one or two ``python -m rf_sb3 train`` runs (1 torch thread each, ``--parallel`` of
them at a time so both cores work and the runs share the machine's load) with the same budget of
wall-clock minutes per recipe and checkpoints every ``--minutes / --points`` minutes. A
checkpoint's CPU-minutes are its wall minutes scaled by its run's measured CPU/wall ratio
(``os.wait4`` rusage of the run).

``evaluate`` plans a **validation** set (``paper`` regime, seed 5020 — used for nothing else)
with every checkpoint three ways (greedy, greedy + exact modes ``mode_dp``, the 8 symmetries each
refined by ``mode_dp``) and takes the gap ``cost / local_search − 1``. ``report`` picks each
recipe's checkpoint with the lowest validation symmetry + mode_dp gap and plans the **evaluation**
set ``paper_n20`` (the fixed set of ``rf_sb3.benchmarking.datasets``, seed 3020, which no training
or validation draw uses) with it, against ``nearest`` and ``two_stage`` on the same missions; the
table goes to ``--out``/``report.md``, the validation curve to ``--out``/``recipe_study.png``.

Everything is kept under ``--out`` (default ``results/recipes``): per recipe ``<recipe>/stage<k>/``
(logs, checkpoints, ``manifest.json``), and ``validation.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
N_AREAS = 20
VAL_SEED = 5020
DECODES: dict[str, dict[str, str]] = {
    "greedy": {"decode": "greedy"},
    "greedy+mode_dp": {"decode": "greedy", "refine": "mode_dp"},
    "symmetry+mode_dp": {"decode": "symmetry", "refine": "mode_dp"},
}
RULE = "symmetry+mode_dp"


@dataclass(frozen=True)
class Stage:
    """One ``rf-sb3 train`` run of a recipe.

    :param algo: ``--algo``
    :param params: ``--params`` overrides of the algorithm's zoo config
    :param share: fraction of the recipe's minutes
    :param init_from_previous: warm start from the previous stage's final model
    :param conf: ``--conf`` (a YAML of ``zoo_configs/``; default the algorithm's own)
    :param env_kwargs: more ``--env-kwargs`` (beside ``n_areas``)
    """

    algo: str
    params: tuple[str, ...] = ()
    share: float = 1.0
    init_from_previous: bool = False
    conf: str | None = None
    env_kwargs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Recipe:
    """A named training recipe: its stages, run in order within the recipe's budget.

    :param episodes_per_mission: episodes each drawn mission is played as (POMO's shared baseline:
        starts × symmetries), so that ``missions`` counts distinct training missions
    """

    name: str
    what: str
    stages: tuple[Stage, ...] = field(default_factory=tuple)
    episodes_per_mission: int = 1


RECIPES: dict[str, Recipe] = {
    r.name: r
    for r in (
        Recipe("reinforce", "REINFORCE as shipped (zoo_configs/reinforce.yml: lr 1e-4, rollout baseline)",
               (Stage("reinforce"),)),
        Recipe("reinforce_cpu", "REINFORCE, lr 3e-4, rollout baseline with 12,800-mission epochs, no warm-up",
               (Stage("reinforce", ("learning_rate:0.0003", "epoch_size:12800",
                                    "baseline_kwargs:{warmup_epochs: 0, n_eval: 512}")),)),
        Recipe("pomo", "REINFORCE with POMO's shared baseline (8 first areas per mission, 16 missions x 8)",
               (Stage("reinforce", conf="zoo_configs/reinforce_pomo.yml"),), episodes_per_mission=8),
        Recipe("pomo_aug8", "POMO's shared baseline with x8 symmetry augmentation (2 missions x 8 starts x 8 symmetries)",
               (Stage("reinforce", conf="zoo_configs/reinforce_pomo_aug8.yml"),), episodes_per_mission=64),
        Recipe("imitation", "behaviour cloning of two_stage plans (teacher forcing, random tour rotation)",
               (Stage("imitation", ("n_workers:0",)),)),
        Recipe("imitation_then_reinforce", "imitation for half the budget, then REINFORCE (lr 1e-4, rollout) from it",
               (Stage("imitation", ("n_workers:0",), share=0.5),
                Stage("reinforce", ("epoch_size:12800", "baseline_kwargs:{warmup_epochs: 0, n_eval: 512}"),
                      share=0.5, init_from_previous=True))),
        Recipe("imitation_small", "imitation with a smaller encoder for CPU (d = 64, 2 layers)",
               (Stage("imitation", ("n_workers:0", "policy_kwargs:{embed_dim: 64, n_layers: 2}")),)),
        Recipe("solved_heads", "REINFORCE with solved heads (start and pattern by the mode DP at episode end, the "
               "policy learns the order; zoo_configs/reinforce_solved.yml: lr 3e-4, rollout, 12,800-mission epochs); "
               "its greedy column already has the exact modes (= greedy + mode_dp)",
               (Stage("reinforce", conf="zoo_configs/reinforce_solved.yml"),)),
        Recipe("imitation_solved", "imitation of two_stage plans' order only (solved heads: the loss is on the area "
               "head); greedy already has the exact modes",
               (Stage("imitation", ("n_workers:0",), env_kwargs=("solved_heads:[start,pattern]",)),)),
    )
}  # fmt: skip


def stage_dir(out: Path, recipe: str, k: int) -> Path:
    return out / recipe / f"stage{k}"


def train_command(
    recipe: Recipe, k: int, out: Path, minutes: float, points: int, extra: list[str], seed: int
) -> list[str]:
    """The ``rf-sb3 train`` command line of stage ``k``."""
    stage = recipe.stages[k]
    d = stage_dir(out, recipe.name, k)
    params = [*stage.params, *extra]
    if stage.init_from_previous:
        params.append(f"init_from:{stage_dir(out, recipe.name, k - 1) / 'final.zip'}")
    budget = minutes * stage.share
    return [
        sys.executable, "-m", "rf_sb3", "train", "--algo", stage.algo, *(["--conf", stage.conf] if stage.conf else []),
        "--env-kwargs", f"n_areas:{N_AREAS}", *stage.env_kwargs, "--params", *params,
        "-n", str(10**10), "--max-minutes", f"{budget:.4f}",
        "--checkpoint-minutes", f"{budget / max(1, round(points * stage.share)):.4f}",
        "--log-dir", str(d), "--out", str(d / "final.zip"), "--seed", str(seed),
    ]  # fmt: skip


def run_stage(cmd: list[str], d: Path) -> subprocess.Popen:
    d.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    log = (d / "train.log").open("w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO)


def train(args: argparse.Namespace) -> None:
    """Run every recipe's stages, ``--parallel`` recipes at a time; write each stage's manifest."""
    queue = [RECIPES[name] for name in args.recipes]
    running: dict[int, tuple[Recipe, int, float, list[str], subprocess.Popen]] = {}

    def start(recipe: Recipe, k: int) -> None:
        cmd = train_command(recipe, k, args.out, args.minutes, args.points, args.extra_params, args.seed)
        proc = run_stage(cmd, stage_dir(args.out, recipe.name, k))
        running[proc.pid] = (recipe, k, time.time(), cmd, proc)
        print(f"started {recipe.name} stage {k} (pid {proc.pid})", flush=True)

    while queue or running:
        while queue and len(running) < args.parallel:
            start(queue.pop(0), 0)
        pid, status, usage = os.wait4(-1, 0)
        if pid not in running:
            continue
        recipe, k, t0, cmd, proc = running.pop(pid)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.time() - t0
        manifest = {
            "recipe": recipe.name, "stage": k, "algo": recipe.stages[k].algo, "command": cmd,
            "start": t0, "wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime,
            "returncode": proc.returncode, "loadavg_end": os.getloadavg()[0],
        }  # fmt: skip
        (stage_dir(args.out, recipe.name, k) / "manifest.json").write_text(json.dumps(manifest, indent=1))
        print(f"{recipe.name} stage {k}: rc {proc.returncode}, {wall / 60:.1f} min", flush=True)
        if proc.returncode != 0:
            raise SystemExit(
                f"recipe {recipe.name} stage {k} failed; see {stage_dir(args.out, recipe.name, k)}/train.log"
            )
        if k + 1 < len(recipe.stages):
            start(recipe, k + 1)


def checkpoints(out: Path, recipe: Recipe) -> list[dict]:
    """Every checkpoint of a recipe with its CPU-minutes and distinct training missions (cumulative
    over stages; a mission played as several episodes counts once)."""
    rows, cpu_before, missions_before = [], 0.0, 0
    for k in range(len(recipe.stages)):
        d = stage_dir(out, recipe.name, k)
        manifest = json.loads((d / "manifest.json").read_text())
        ratio = manifest["cpu_s"] / max(manifest["wall_s"], 1e-9)
        stage_missions = 0
        points = []
        for path in (d / "checkpoints").glob("*.zip"):
            m = re.search(r"_(\d+)_steps\.zip$", path.name)
            if m:
                points.append((path, int(m.group(1))))
        final = re.search(r"after (\d+) env steps", (d / "train.log").read_text())
        if final and int(final.group(1)) not in {steps for _, steps in points}:
            points.append((d / "final.zip", int(final.group(1))))  # the end of the budget
        for path, steps in sorted(points, key=lambda q: q[1]):
            missions = steps // N_AREAS // recipe.episodes_per_mission
            stage_missions = max(stage_missions, missions)
            cpu_min = cpu_before + (path.stat().st_mtime - manifest["start"]) * ratio / 60
            rows.append(
                {"path": str(path), "cpu_min": cpu_min, "missions": missions_before + missions, "stage": k}
            )
        cpu_before += manifest["cpu_s"] / 60
        missions_before += stage_missions
    return rows


def plan_gaps(path: str, missions: list, ref: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean/max gap and ms per mission of the three decodes of one checkpoint (batched)."""
    from rf_sb3 import Planner

    planner = Planner.load(path, trusted=True)  # this study's own checkpoints (docs/security.md)
    result = {}
    for label, opts in DECODES.items():
        t0 = time.perf_counter()
        plans = planner.plan(missions, **opts)
        ms = (time.perf_counter() - t0) / len(missions) * 1e3
        gap = np.array([p.cost for p in plans]) / ref - 1.0
        result[label] = {"mean": float(gap.mean()), "max": float(gap.max()), "ms": ms}
    return result


def reference_costs(missions: list, solver: str) -> np.ndarray:
    from rf_sb3.solvers import solve

    return np.array([solve(m, solver, seed=0).cost for m in missions])


def evaluate(args: argparse.Namespace) -> None:
    """Every checkpoint of every recipe on the validation set; written to ``validation.json``."""
    import torch as th

    import envs

    th.set_num_threads(1)
    missions = envs.make_missions("paper", N_AREAS, args.val, seed=VAL_SEED)
    ref = reference_costs(missions, "local_search")
    path = args.out / "validation.json"
    load = [os.getloadavg()[0]]
    fresh = {}
    for name in args.recipes:
        rows = checkpoints(args.out, RECIPES[name])
        for row in rows:
            row["val"] = plan_gaps(row["path"], missions, ref)
            print(f"{name} {Path(row['path']).name}: {row['val'][RULE]['mean']:.4f}", flush=True)
        fresh[name] = rows
    load.append(os.getloadavg()[0])
    # Evaluating some recipes keeps every other recipe's rows (same validation set only), read
    # just before writing: another evaluate may have written its own since this one started.
    results = {"val": args.val, "seed": VAL_SEED, "load": load, "recipes": {}}
    if path.is_file():
        before = json.loads(path.read_text())
        if (before.get("val"), before.get("seed")) == (args.val, VAL_SEED):
            results["recipes"] = dict(before["recipes"])
            results["load"] = [*before.get("load", []), *load]
    results["recipes"].update(fresh)
    from rf_sb3.io.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(results, indent=1))


def pct(x: float) -> str:
    return f"{100 * x:.2f} %"


def report(args: argparse.Namespace) -> str:
    """Best validation checkpoint per recipe on the evaluation set; table into ``--doc``, curve PNG."""
    import torch as th

    from rf_sb3.benchmarking.datasets import eval_set

    th.set_num_threads(1)
    val = json.loads((args.out / "validation.json").read_text())
    others = sorted(set(val["recipes"]) - set(RECIPES))  # evaluated by a checkout with more recipes
    val["recipes"] = {k: v for k, v in val["recipes"].items() if k in RECIPES}
    missions = eval_set("paper_n20").missions(args.eval)
    ref = reference_costs(missions, "local_search")
    load0 = os.getloadavg()[0]
    common = min((rows[-1]["cpu_min"] for rows in val["recipes"].values() if rows), default=0.0)
    lines = [
        f"| recipe | CPU-min | missions | val sym+dp at {common:.1f} CPU-min | chosen at (CPU-min) | val sym+dp "
        "| greedy | greedy + mode_dp | symmetry + mode_dp | ms / mission (sym+dp) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for solver in ("nearest", "two_stage"):
        t0 = time.perf_counter()
        gap = reference_costs(missions, solver) / ref - 1.0
        ms = (time.perf_counter() - t0) / len(missions) * 1e3
        lines.append(
            f"| `{solver}` (reference) | | | | | | {pct(gap.mean())} | | | {ms:.1f} (one at a time) |"
        )
    for name, rows in val["recipes"].items():
        if not rows:
            lines.append(f"| {name} | | | | no checkpoint | | | | | |")
            continue
        best = min(rows, key=lambda r: r["val"][RULE]["mean"])
        ev = plan_gaps(best["path"], missions, ref)
        last = rows[-1]
        at_common = (
            min(r["val"][RULE]["mean"] for r in rows if r["cpu_min"] <= common + 1e-9)
            if any(r["cpu_min"] <= common + 1e-9 for r in rows)
            else float("nan")
        )
        lines.append(
            f"| {name} | {last['cpu_min']:.1f} | {last['missions']:,} | {pct(at_common)} | {best['cpu_min']:.1f} | "
            f"{pct(best['val'][RULE]['mean'])} | {pct(ev['greedy']['mean'])} | {pct(ev['greedy+mode_dp']['mean'])} | "
            f"{pct(ev[RULE]['mean'])} | {ev[RULE]['ms']:.1f} |"
        )
    load1 = os.getloadavg()[0]
    what = "\n".join(f"- `{r}`: {RECIPES[r].what}" for r in val["recipes"])
    if others:
        what += f"\n- not shown (in validation.json, not defined in this checkout): {', '.join(others)}"
    body = "\n".join(
        [
            f"Regenerated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by "
            "`python benchmarks/recipe_study.py report`. Gap = cost / `local_search` − 1, mean over the "
            f"first {args.eval} missions of the evaluation set `paper_n20`; each recipe's checkpoint chosen "
            f"by the lowest symmetry + mode_dp gap on {val['val']} validation missions (seed {val['seed']}). "
            f"Model planning batched (64), 1 torch thread. The runs' CPU-minutes differ (the machine's load "
            f"varied), so `val sym+dp at {common:.1f} CPU-min` compares them at the smallest budget any "
            "recipe got: the best validation checkpoint within it. `missions` counts distinct training "
            "missions (the POMO recipes play each as 8 or 64 episodes). Shared 2-core machine: load "
            f"{min(val['load'] + [load0]):.1f}-{max(val['load'] + [load1]):.1f} while evaluating.",
            "",
            what,
            "",
            *lines,
            "",
            f"![validation gap against CPU-minutes]({args.png.name})",
        ]
    )
    plot_curves(val, args.png)
    from rf_sb3.io.atomic import write_text_atomic

    write_text_atomic(args.out / "report.md", body + "\n")
    return body


def plot_curves(val: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for name, rows in val["recipes"].items():
        xs = [r["cpu_min"] for r in rows]
        for ax, label in zip(axes, ("greedy", RULE)):
            ax.plot(xs, [100 * r["val"][label]["mean"] for r in rows], marker="o", label=name)
    for ax, label in zip(axes, ("greedy", RULE)):
        ax.set_title(f"{label} (validation)")
        ax.set_xlabel("CPU-minutes")
        ax.set_ylabel("mean gap to local_search (%)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(png)


def recipe_list(text: str) -> list[str]:
    names = [s for s in text.split(",") if s]
    unknown = [s for s in names if s not in RECIPES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown recipe(s) {unknown}; known: {list(RECIPES)}")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("command", choices=("train", "evaluate", "report"))
    p.add_argument(
        "--recipes", type=recipe_list, default=list(RECIPES), help="comma-separated (default: all)"
    )
    p.add_argument("--out", type=Path, default=REPO / "results" / "recipes")
    p.add_argument("--minutes", type=float, default=20.0, help="wall-clock minutes per recipe")
    p.add_argument("--points", type=int, default=5, help="checkpoints per recipe")
    p.add_argument("--parallel", type=int, default=2, help="recipes trained at once (1 thread each)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--extra-params", nargs="*", default=[], help="more --params for every stage (tests)")
    p.add_argument("--val", type=int, default=128, help="validation missions (seed 5020)")
    p.add_argument("--eval", type=int, default=256, help="missions of the evaluation set paper_n20")
    p.add_argument("--png", type=Path, default=None, help="the curve (default: OUT/recipe_study.png)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.png is None:
        args.png = args.out / "recipe_study.png"
    if args.command == "train":
        train(args)
    elif args.command == "evaluate":
        evaluate(args)
    else:
        print(report(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
