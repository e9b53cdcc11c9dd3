"""REINFORCE training throughput (fused against eager edge update, optionally compiled); profile of an update.

Each engine trains ``RouteFormerPolicy`` (paper configuration: L = 3, d = 128, 8 attention heads)
with the rollout baseline (its greedy episode of the frozen policy included) on ``n``-area
paper-regime missions, ``batch`` missions per update, 1 torch thread, in a fresh interpreter;
the engines alternate round by round so all see the same machine load, and each figure is the
best round (missions per second; a mission = one whole ``n``-area episode). The engines: the
default (the training edge update in fused numba kernels), the eager edge update
(``fused_edge.ENABLED = False``) and, with ``--compile``, ``policy_kwargs={"compile_encoder":
True}`` (its compile time, in the warm-up updates, is reported apart). Then imitation updates
(fused and eager), a same-seed loss check of fused against eager, the parts of one update and a
bound for the encoder's forward + backward.

    python benchmarks/reinforce_throughput.py --n 20 --batch 128 --updates 4 --rounds 3 --compile

Writes ``reinforce_throughput.md`` and ``reinforce_throughput.csv`` (one row per engine and
round) under ``--out``. With ``--memory`` it measures only the resident memory of a fresh training
process at its stages (fused and eager edge update): ``reinforce_memory_stages.md``.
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
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rf_sb3 import REINFORCE

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import best_cpu_seconds, write_csv, write_report  # noqa: E402


def make_reinforce(n: int, batch: int, compile_encoder: bool = False) -> REINFORCE:
    """The timed setup, on one torch thread: REINFORCE with a rollout baseline on ``batch``
    missions of ``n`` areas, seed 0 (imports the ``rf_sb3`` on the path; ``compile_encoder`` only
    where that ``rf_sb3`` has it)."""
    import torch as th

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    th.set_num_threads(1)
    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    return REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="rollout",
        baseline_kwargs={"n_eval": batch, "warmup_epochs": 0},
        epoch_size=batch * 10_000,
        seed=0,
        **({"policy_kwargs": {"compile_encoder": True}} if compile_encoder else {}),
    )


def set_fused(fused: bool) -> None:
    """Switch the fused training edge update (``rf_sb3.policy.fused_edge.ENABLED``) of the imported
    ``rf_sb3``."""
    try:
        from rf_sb3.policy import fused_edge
    except ImportError:
        return
    fused_edge.ENABLED = fused


def reinforce_rate(
    n: int, batch: int, updates: int, compile_encoder: bool = False, fused: bool = True
) -> tuple[float, float, float]:
    """Missions per second of ``updates`` REINFORCE updates after warm-up updates (one; two with
    ``compile_encoder``, whose first calls compile) of whatever ``rf_sb3`` is importable (this
    checkout, or a fresh interpreter): per second of wall-clock time and per second of
    this process's CPU time (less sensitive to the other jobs on the shared cores, which take turns
    on them), and the warm-up's wall-clock seconds. ``fused=False``: the eager edge update."""
    set_fused(fused)
    algo = make_reinforce(n, batch, compile_encoder)
    t0 = time.perf_counter()
    algo.learn(n * batch * (2 if compile_encoder else 1))  # warm-up (allocations, first calls, compiling)
    warm = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    algo.learn(n * batch * updates, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return batch * updates / wall, batch * updates / cpu, warm


def _in_fresh_interpreter(src: Path, call: str, what: str) -> Any:
    """Evaluate ``call`` (an expression of this module's functions) in a fresh interpreter importing
    the code under ``src`` (its own peak memory and start-up state); its JSON result."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1"}
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parent)!r}); "
        f"import reinforce_throughput as rt; import json; print(json.dumps(rt.{call}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=src, env=env, capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        raise RuntimeError(f"{what} under {src} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_rate(
    src: Path, n: int, batch: int, updates: int, compile_encoder: bool = False, fused: bool = True
) -> tuple[float, float, float]:
    """:func:`reinforce_rate` in a fresh interpreter importing the code under ``src``."""
    call = f"reinforce_rate({n}, {batch}, {updates}, {compile_encoder}, {fused})"
    wall, cpu, warm = _in_fresh_interpreter(src, call, "throughput run")
    return float(wall), float(cpu), float(warm)


def label_file(n: int, batch: int, dest: Path) -> Path:
    """A label file of ``2 · batch`` ``two_stage`` plans of paper-regime missions (seed 1)."""
    from rf_sb3.algos.labels import SolverLabels, generate_labels, save_labels

    path = dest / "labels.npz"
    save_labels(
        path, generate_labels(SolverLabels(n_areas=n, batch_size=batch, seed=1), 2 * batch), 0.01, "transit"
    )
    return path


def make_imitation(n: int, batch: int, labels: Path):
    """Imitation (teacher forcing on ``labels``) of the paper configuration, seed 0, one torch thread."""
    import torch as th

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import Imitation

    th.set_num_threads(1)
    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    return Imitation("RouteFormerPolicy", env, label_file=str(labels), val_missions=0, eval_freq=0, seed=0)


def imitation_rate(n: int, batch: int, updates: int, labels: Path, fused: bool) -> tuple[float, float]:
    """Missions per second (wall clock, process CPU time) of ``updates`` imitation updates from a
    label file after a warm-up update, in this process, with or without the fused edge update."""
    set_fused(fused)
    algo = make_imitation(n, batch, labels)
    algo.learn(n * batch)
    t0, c0 = time.perf_counter(), time.process_time()
    algo.learn(n * batch * updates, reset_num_timesteps=False, log_interval=0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    set_fused(True)
    return batch * updates / wall, batch * updates / cpu


def update_losses(algo, steps: int) -> list[float]:
    """``train/loss`` of each of the updates of ``algo.learn(steps)``."""
    from stable_baselines3.common.callbacks import BaseCallback

    losses: list[float] = []

    class Losses(BaseCallback):
        def _on_rollout_start(self) -> None:  # the previous update's logs, if any
            logs = getattr(self.model, "_train_logs", None)
            if logs:
                losses.append(float(logs["train/loss"]))

        def _on_step(self) -> bool:
            return True

    algo.learn(steps, callback=Losses(), log_interval=0)
    losses.append(float(algo._train_logs["train/loss"]))
    return losses


def training_match(
    n: int, batch: int, updates: int, labels: Path
) -> dict[str, tuple[list[float], list[float]]]:
    """Per-update losses of REINFORCE (rollout baseline) and Imitation from the same seed, fused
    edge update against eager: ``{algo: (fused losses, eager losses)}``."""
    out = {}
    for name, make in (
        ("REINFORCE", lambda: make_reinforce(n, batch)),
        ("Imitation", lambda: make_imitation(n, batch, labels)),
    ):
        runs = []
        for fused in (True, False):
            set_fused(fused)
            runs.append(update_losses(make(), n * batch * updates))
        set_fused(True)
        out[name] = (runs[0], runs[1])
    return out


def profile_update(n: int, batch: int, repeats: int = 3) -> list[tuple[str, float]]:
    """Best-of-``repeats`` milliseconds of CPU time of the parts of one update of this checkout."""
    import torch as th

    from envs import make_missions

    algo = make_reinforce(n, batch)
    policy = algo.policy
    player = algo.player_for(policy)
    frozen = algo.baseline.player
    missions = make_missions("paper", n, batch, seed=0)

    def best(fn) -> float:  # CPU time of this process: the other jobs' turns on the cores left out
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            fn()
            times.append(time.process_time() - t0)
        return min(times) * 1e3

    obs = player.observe(missions)

    def encode_nograd() -> None:
        with th.no_grad():
            policy.encode(obs)

    def encode_backward() -> None:
        policy.encode(obs).nodes.sum().backward()

    def encode_backward_eager() -> None:
        set_fused(False)
        try:
            encode_backward()
        finally:
            set_fused(True)

    def sampled_backward() -> None:
        ep = player.play(obs)
        (ep.costs.detach() * ep.log_prob).mean().backward()

    def baseline_episode() -> None:
        with th.inference_mode():
            frozen.play(obs, deterministic=True)

    def whole_update() -> None:
        algo.learn(n * batch, reset_num_timesteps=False)

    policy.set_training_mode(True)
    whole_update()  # warm-up
    return [
        ("reset observation of 128 missions (numpy, then tensors)", best(lambda: player.observe(missions))),
        ("encoder forward, no grad", best(encode_nograd)),
        ("encoder forward + backward (fused edge update)", best(encode_backward)),
        ("encoder forward + backward, eager edge update", best(encode_backward_eager)),
        ("sampled episode (encode + 20 decoder steps, with grad) + backward", best(sampled_backward)),
        ("greedy baseline episode (frozen policy, inference mode)", best(baseline_episode)),
        ("whole update (draw, sampled episode, baseline, optimizer step)", best(whole_update)),
    ]


def encoder_bound(n: int, batch: int, repeats: int = 3) -> dict[str, float]:
    """A roofline-style bound of the encoder's forward + backward (paper configuration, training mode).

    Counts, with a dispatch mode over every aten operation of one forward + backward, the matrix
    FLOPs (``mm``/``addmm``/``bmm``) and how many times a tensor of the dense edge size
    ``B · N · N · d`` is read or written (memory passes), then measures what this core does on the
    same sizes: the edge-sized matrix product's GFLOP/s and an edge-sized elementwise product's
    GB/s. ``ideal_ms`` is the time if the FLOPs ran at the measured matrix rate and only the
    passes a fully fused kernel needs (read ``e`` and write ``e'`` per edge layer, read ``e`` for
    the last layer's messages, the same again for the gradients) moved memory;
    ``unfused_ms`` the same with the passes counted on the eager edge update, ``fused_ms`` with
    those of the fused one (the aten operations counted, plus the numba kernels' own passes,
    :data:`rf_sb3.policy.fused_edge.KERNEL_PASSES`, which no dispatch mode sees).
    """
    import torch as th
    from torch.utils._python_dispatch import TorchDispatchMode

    from envs import make_missions
    from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
    from rf_sb3.policy.observation import action_space, observation_space
    from rf_sb3.policy.state import MissionTensors

    th.set_num_threads(1)
    th.manual_seed(0)
    policy = RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-4)
    policy.set_training_mode(True)
    obs = EpisodePlayer(policy).observe(make_missions("paper", n, batch, seed=0))
    d = policy.embed_dim
    edge = batch * n * n * d
    tally = {"flops": 0.0, "passes": 0}

    class Count(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if func.is_view:  # no memory moved
                return out
            name = func.__name__
            tensors = [a for a in args if isinstance(a, th.Tensor)]
            if name.startswith(("mm", "addmm", "bmm")):
                a, b = tensors[-2], tensors[-1]
                tally["flops"] += 2.0 * a.numel() * b.shape[-1]
            outs = out if isinstance(out, (tuple, list)) else [out]
            if name.startswith("new_") or name.endswith("_like"):  # allocations: only zero fills write
                tensors = []
                outs = outs if "zeros" in name else []
            tally["passes"] += sum(
                1 for t in [*tensors, *outs] if isinstance(t, th.Tensor) and t.numel() == edge
            )
            return out

    m = MissionTensors.from_obs(obs)

    def fwd_bwd() -> None:
        policy.encoder(m.corners, m.centers, m.area_mask).sum().backward()

    def fwd_bwd_eager() -> None:
        set_fused(False)
        try:
            fwd_bwd()
        finally:
            set_fused(True)

    with Count():
        fwd_bwd_eager()
    eager_passes = tally["passes"]
    tally["flops"], tally["passes"] = 0.0, 0
    with Count():
        fwd_bwd()
    from rf_sb3.policy.fused_edge import KERNEL_PASSES

    edge_layers = sum(1 for layer in policy.encoder.layers if layer.update_edges)
    kernel_passes = KERNEL_PASSES["rank1"] + (edge_layers - 1) * KERNEL_PASSES["dense"]

    def best(fn) -> float:  # CPU time of this process, as the profile
        return best_cpu_seconds(fn, repeats)

    x = th.randn(edge // d, d)
    w = th.randn(d, d)
    gemm_s = best(lambda: x @ w)
    gflops = 2.0 * x.shape[0] * d * d / gemm_s / 1e9
    y = th.randn(edge // d, d)
    mul_s = best(lambda: x * y)
    gbps = 3 * edge * 4 / mul_s / 1e9  # two reads and one write
    layers = len(policy.encoder.layers)
    min_passes = 2 * (
        2 * (layers - 1) + 1
    )  # forward: e in, e' out per edge layer, e in for the last; backward alike
    compute_ms = tally["flops"] / (gflops * 1e9) * 1e3
    pass_ms = edge * 4 / (gbps * 1e9) * 1e3
    fused_passes = tally["passes"] + kernel_passes
    return {
        "measured_ms": best(fwd_bwd) * 1e3,
        "measured_eager_ms": best(fwd_bwd_eager) * 1e3,
        "gflop": tally["flops"] / 1e9,
        "gemm_gflops": gflops,
        "edge_mb": edge * 4 / 1e6,
        "passes": float(eager_passes),
        "fused_passes": float(fused_passes),
        "kernel_passes": float(kernel_passes),
        "min_passes": float(min_passes),
        "bandwidth_gbps": gbps,
        "compute_ms": compute_ms,
        "ideal_ms": compute_ms + min_passes * pass_ms,
        "unfused_ms": compute_ms + eager_passes * pass_ms,
        "fused_ms": compute_ms + fused_passes * pass_ms,
    }


def _resident_mb() -> tuple[float, float]:
    """This process's resident set and its peak so far (``VmRSS``, ``VmHWM`` of ``/proc/self/status``), MB."""
    values = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(("VmRSS:", "VmHWM:")):
                key, value = line.split(":")
                values[key] = int(value.split()[0]) / 1024
    return values["VmRSS"], values["VmHWM"]


def _grading_stage() -> str:
    """The memory table's label of the baseline's grading pass, with the batch size it uses."""
    from rf_sb3.algos.route_algorithm import RouteFormerAlgorithm

    return f"greedy evaluation of 1,024 missions (batches of {RouteFormerAlgorithm.eval_batch_size})"


def memory_stages(n: int, batch: int, fused: bool) -> dict[str, object]:
    """Resident memory (MB, ``(now, peak so far)``) of a fresh REINFORCE process at its stages, with
    or without the fused edge update: constructed (rollout baseline with its default 1,024
    evaluation missions); a greedy evaluation of 1,024 missions (what the baseline does at an epoch
    end, in the algorithm's grading batches of ``eval_batch_size`` missions); one sampled training
    episode with autograd (and the bytes of the tensors autograd saved for its backward, counted by
    storage); one update; an epoch end."""
    import torch as th

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    set_fused(fused)
    th.set_num_threads(1)
    stages: dict[str, object] = {"imports": _resident_mb()}
    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    algo = REINFORCE("RouteFormerPolicy", env, baseline="rollout", epoch_size=batch * 2, seed=0)
    stages["constructed"] = _resident_mb()
    algo.player_for(algo.policy).greedy_costs(algo.draw_missions(algo.baseline.n_eval))
    stages[_grading_stage()] = _resident_mb()
    storages: dict[int, int] = {}

    def pack(t: th.Tensor) -> th.Tensor:
        storages[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
        return t

    algo.policy.set_training_mode(True)
    with th.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        played = algo.play(algo.policy, algo.draw_missions(batch), deterministic=False)
    stages["one sampled episode with autograd"] = _resident_mb()
    stages["saved_mb"] = sum(storages.values()) / 2**20
    del played
    algo.learn(n * batch)
    stages["after one update"] = _resident_mb()
    algo.learn(n * batch * 2, reset_num_timesteps=False)  # the second update ends the first epoch
    stages["after an epoch end (baseline evaluation)"] = _resident_mb()
    return stages


def run_memory(n: int, batch: int, fused: bool) -> dict[str, object]:
    """:func:`memory_stages` in a fresh interpreter (its own peak)."""
    return _in_fresh_interpreter(ROOT, f"memory_stages({n}, {batch}, {fused})", "memory run")


def memory_report(n: int, batch: int) -> str:
    """The ``Peak resident memory`` subsection: :func:`run_memory` fused and eager."""
    runs = {"eager edge update": run_memory(n, batch, False), "fused edge update": run_memory(n, batch, True)}
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    names = [
        "imports",
        "constructed",
        _grading_stage(),
        "one sampled episode with autograd",
        "after one update",
        "after an epoch end (baseline evaluation)",
    ]
    lines = [
        f"`python benchmarks/reinforce_throughput.py --memory --n {n} --batch {batch}` ({stamp}, load "
        f"{os.getloadavg()[0]:.2f}): a fresh process per column, REINFORCE with the rollout baseline "
        f"(default 1,024 evaluation missions), paper configuration, {batch} missions of {n} areas per "
        "update, 1 torch thread; resident set (`VmRSS`) and its peak so far (`VmHWM`), MB.",
        "",
        "| stage | " + " | ".join(f"{k}: now / peak" for k in runs) + " |",
        "|---|" + "---:|" * len(runs),
    ]
    for name in names:
        cells = [f"{r[name][0]:,.0f} / {r[name][1]:,.0f}" for r in runs.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append(
        "| tensors autograd saves for one sampled episode's backward | "
        + " | ".join(f"{r['saved_mb']:,.0f}" for r in runs.values())
        + " |"
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--updates", type=int, default=4, help="timed updates per round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "reinforce_throughput", help="output folder"
    )
    parser.add_argument("--compile", action="store_true", help="also time compile_encoder=True")
    parser.add_argument("--match-updates", type=int, default=3, help="updates of the fused/eager loss check")
    parser.add_argument(
        "--memory", action="store_true", help="only the resident-memory stages (fused and eager)"
    )
    args = parser.parse_args()
    if args.memory:
        write_report(memory_report(args.n, args.batch), args.out / "reinforce_memory_stages.md")
        return

    loads = [os.getloadavg()[0]]
    # (name, compile_encoder, fused edge update)
    engines = [("fused", False, True), ("eager", False, False)]
    if args.compile:
        engines.append(("compile_encoder", True, True))
    names = [e[0] for e in engines]
    rates: dict[str, list[float]] = {name: [] for name in names}
    cpu_rates: dict[str, list[float]] = {name: [] for name in names}
    warmups: dict[str, list[float]] = {name: [] for name in names}
    imitation = {"fused": ([], []), "eager": ([], [])}
    with tempfile.TemporaryDirectory(prefix="rf_throughput_") as tmp:
        for r in range(args.rounds):
            for name, compiled, fused in engines:
                wall, cpu, warm = run_rate(ROOT, args.n, args.batch, args.updates, compiled, fused)
                rates[name].append(wall)
                cpu_rates[name].append(cpu)
                warmups[name].append(warm)
                loads.append(os.getloadavg()[0])
                print(
                    f"round {r}: {name} {wall:.1f} missions/s, {cpu:.1f} per CPU-second, warm-up "
                    f"{warm:.1f} s (load {loads[-1]:.2f})",
                    flush=True,
                )
        labels = label_file(args.n, args.batch, Path(tmp))
        for r in range(args.rounds):
            for kind in ("fused", "eager") if r % 2 == 0 else ("eager", "fused"):
                wall, cpu = imitation_rate(args.n, args.batch, args.updates, labels, kind == "fused")
                imitation[kind][0].append(wall)
                imitation[kind][1].append(cpu)
                loads.append(os.getloadavg()[0])
                print(
                    f"round {r}: imitation, {kind} {wall:.1f} missions/s, {cpu:.1f} per CPU-second",
                    flush=True,
                )
        match = training_match(args.n, args.batch, args.match_updates, labels)
        loads.append(os.getloadavg()[0])
    parts = profile_update(args.n, args.batch)
    loads.append(os.getloadavg()[0])
    bound = encoder_bound(args.n, args.batch)
    loads.append(os.getloadavg()[0])
    eager, eager_cpu_rate = max(rates["eager"]), max(cpu_rates["eager"])
    fmt = ", ".join
    flags = " --compile" if args.compile else ""
    labels_ = {
        "fused": "fused edge update (default)",
        "eager": "eager edge update (`fused_edge.ENABLED = False`)",
        "compile_encoder": "`compile_encoder=True`",
    }
    lines = [
        f"`python benchmarks/reinforce_throughput.py --n {args.n} --batch {args.batch} --updates "
        f"{args.updates} --rounds {args.rounds}{flags}`: REINFORCE with the rollout baseline, paper "
        f"configuration (L = 3, d = 128, 8 attention heads), {args.batch} paper-regime missions of "
        f"{args.n} areas per update, 1 torch thread, each engine in a fresh interpreter, alternating "
        f"round by round, {args.updates} timed updates per round after the warm-up, best round kept. "
        "Missions per second of wall-clock time and per second of the process's own CPU time (the "
        "steadier measure on a shared machine). 1-minute load average during the run: "
        f"{min(loads):.2f}-{max(loads):.2f}.",
        "",
        "| engine | missions/s (wall), each round | best | ratio to eager | missions per CPU-second, "
        "each round | best | ratio to eager | warm-up s |",
        "|---|---|---:|---:|---|---:|---:|---:|",
    ]
    for name in names:
        best_wall, best_cpu = max(rates[name]), max(cpu_rates[name])
        lines.append(
            f"| {labels_[name]} | {fmt(f'{x:.1f}' for x in rates[name])} | {best_wall:.1f} | "
            f"{best_wall / eager:.2f}× | {fmt(f'{x:.1f}' for x in cpu_rates[name])} | "
            f"{best_cpu:.1f} | {best_cpu / eager_cpu_rate:.2f}× | {min(warmups[name]):.1f} |"
        )
    eager_cpu = max(imitation["eager"][1])
    lines += [
        "",
        f"Imitation updates (teacher forcing on a label file of `two_stage` plans, what trains the "
        f"shipped models; same policy and batch, {args.updates} timed updates after a warm-up, in this "
        "process, fused and eager alternating, best round kept):",
        "",
        "| imitation update | missions/s (wall), each round | best | missions per CPU-second, each round "
        "| best | ratio (CPU) |",
        "|---|---|---:|---|---:|---:|",
    ]
    for kind in ("eager", "fused"):
        walls, cpus = imitation[kind]
        lines.append(
            f"| {kind} edge update | {fmt(f'{x:.1f}' for x in walls)} | {max(walls):.1f} | "
            f"{fmt(f'{x:.1f}' for x in cpus)} | {max(cpus):.1f} | {max(cpus) / eager_cpu:.2f}× |"
        )
    lines += [
        "",
        f"Same training from the same seed (seed 0, {args.match_updates} updates of {args.batch} "
        "missions), fused against eager edge update, `train/loss` of each update:",
        "",
        "| algorithm | fused | eager | largest relative difference |",
        "|---|---|---|---:|",
    ]
    for name, (fused_l, eager_l) in match.items():
        rel = max(abs(a - b) / max(abs(b), 1e-12) for a, b in zip(fused_l, eager_l))
        lines.append(
            f"| {name} | {fmt(f'{x:.6g}' for x in fused_l)} | {fmt(f'{x:.6g}' for x in eager_l)} | {rel:.1e} |"
        )
    lines += [
        "",
        f"Where the time of one update goes (default engine; best of 3, ms of CPU "
        f"time, same run; {args.batch} missions):",
        "",
        "| part | ms | missions/s if it were alone |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {ms:.0f} | {args.batch / ms * 1e3:,.0f} |" for name, ms in parts]
    lines += [
        "",
        "A bound for the encoder's forward + backward (the largest part; same run, `encoder_bound`): "
        "the matrix FLOPs and the passes over dense edge-sized tensors "
        f"(B · N · N · d floats = {bound['edge_mb']:.1f} MB) counted over every aten operation (and, "
        "fused, the numba kernels' own passes), and what this core does on those sizes (CPU time, as "
        "the profile).",
        "",
        "| quantity | value |",
        "|---|---:|",
        f"| matrix FLOPs (forward + backward) | {bound['gflop']:.2f} GFLOP |",
        f"| this core's rate on the edge-sized matrix product | {bound['gemm_gflops']:.0f} GFLOP/s |",
        f"| → matrix products alone | {bound['compute_ms']:.0f} ms |",
        f"| edge-sized tensors read or written, eager edge update (counted) | {bound['passes']:.0f} passes |",
        f"| the same, fused edge update (counted, of them {bound['kernel_passes']:.0f} in the numba kernels) "
        f"| {bound['fused_passes']:.0f} passes |",
        f"| fewest passes a fully fused kernel needs | {bound['min_passes']:.0f} passes |",
        f"| this core's bandwidth on an edge-sized elementwise product | {bound['bandwidth_gbps']:.1f} GB/s |",
        f"| bound with the eager passes (matrix time + passes × size / bandwidth) | {bound['unfused_ms']:.0f} ms |",
        f"| bound with the fused passes | {bound['fused_ms']:.0f} ms |",
        f"| bound with the fewest passes | {bound['ideal_ms']:.0f} ms |",
        f"| measured, eager edge update | {bound['measured_eager_ms']:.0f} ms |",
        f"| measured, fused edge update | {bound['measured_ms']:.0f} ms |",
    ]
    write_report("\n".join(lines), args.out / "reinforce_throughput.md")
    rows = [
        {"engine": name, "round": r, "missions_per_s": w, "missions_per_cpu_s": c, "warmup_s": u}
        for name in names
        for r, (w, c, u) in enumerate(zip(rates[name], cpu_rates[name], warmups[name]))
    ]
    rows += [
        {
            "engine": f"imitation, {kind}",
            "round": r,
            "missions_per_s": w,
            "missions_per_cpu_s": c,
            "warmup_s": None,
        }
        for kind, (walls, cpus) in imitation.items()
        for r, (w, c) in enumerate(zip(walls, cpus))
    ]
    write_csv(rows, args.out / "reinforce_throughput.csv")


if __name__ == "__main__":
    main()
