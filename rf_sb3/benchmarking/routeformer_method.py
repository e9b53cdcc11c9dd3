"""The ``routeformer`` benchmark method: the learned planner (:class:`rf_sb3.planner.Planner`).

Spec options (``rf-sb3 benchmark --methods routeformer:model=paper:decode=symmetry:refine=mode_dp``):

* ``model``: a shipped model's name or a model ``.zip`` (default: the shipped default model);
* ``decode``: ``greedy`` (default), ``sample``, ``symmetry``, ``clusters`` or ``two_stage`` (a
  hybrid start); ``samples``, ``starts`` (multi-start greedy rollouts, e.g.
  ``decode=symmetry:starts=4``): see ``Planner.plan``;
* ``refine``: ``None`` (default), ``mode_dp``, ``local_search`` or ``redecode``; ``rounds``: the most
  rounds of ``redecode`` (default ``rf_sb3.redecode.default_rounds``; ``fast``: ``fast_rounds``);
* ``batch_size``: missions decoded together (default 64); ``device``: torch device (default
  ``auto``: CUDA when present);
* ``max_areas``: refuse missions of more areas (``Planner.load(..., max_areas=)``; default: none,
  any size plans);
* ``trusted``: ``true`` for a training checkpoint you trust as ``model`` (SB3 unpickles it, which
  can run code; ``Planner.load(..., trusted=True)``); weights-only zips need no trust. It is not
  part of the cache key (it does not change the plans).

Time per mission is honest for a batched planner (the table label ends in ``[batch B]``): each batch of ``batch_size`` missions is timed
as a whole (decoding and refinement) and every mission of it gets the batch time divided by the
batch size. Model loading and the first (warm-up) batch are not timed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

from envs import Mission
from rf_sb3.benchmarking.methods import Method, MethodResult

#: missions decoded together when ``batch_size`` is not given
DEFAULT_BATCH_SIZE = 64


class RouteFormerMethod(Method):
    """The learned planner under benchmark.

    :param model: shipped model name, model zip path, or ``None`` (the default shipped model)
    :param decode: one of ``rf_sb3.planner.DECODES``
    :param refine: one of ``rf_sb3.planner.REFINES`` (the string ``"None"`` also means none)
    :param samples: sampled rollouts (see ``Planner.plan``)
    :param starts: greedy rollouts per mission and symmetry, multi-start (see ``Planner.plan``)
    :param batch_size: missions per batched decode
    :param device: torch device
    :param seed: seed of sampled decoding and of the local search
    :param max_areas: refuse missions of more areas (``None``: any size)
    :param rounds: the most rounds of ``refine="redecode"`` (``None``: the default)
    :param trusted: ``model`` is a training checkpoint you trust (see ``Planner.load``)
    :param label: table label
    :raises ValueError: naming the bad option; ``ModelNotFoundError`` for a missing model
    """

    name = "routeformer"

    def __init__(
        self,
        model: str | os.PathLike | None = None,
        decode: str = "greedy",
        refine: str | None = None,
        samples: int | None = None,
        starts: int = 1,
        batch_size: int = DEFAULT_BATCH_SIZE,
        device: str = "auto",
        seed: int = 0,
        max_areas: int | None = None,
        trusted: bool = False,
        rounds: int | str | None = None,
        label: str | None = None,
    ) -> None:
        from rf_sb3.models.registry import resolve
        from rf_sb3.planner import DECODES, REFINES

        if refine in ("None", "none", ""):
            refine = None
        if decode not in DECODES:
            raise ValueError(f"routeformer: unknown decode {decode!r}; choose one of {list(DECODES)}")
        if refine not in REFINES:
            raise ValueError(f"routeformer: unknown refine {refine!r}; choose one of {list(REFINES)}")
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"routeformer: batch_size must be a positive integer, got {batch_size!r}")
        if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
            raise ValueError(f"routeformer: samples must be a positive integer, got {samples!r}")
        if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
            raise ValueError(f"routeformer: starts must be a positive integer, got {starts!r}")
        if starts > 1 and decode not in ("greedy", "symmetry"):
            raise ValueError("routeformer: starts > 1 needs decode=greedy or decode=symmetry")
        from rf_sb3.redecode import check_rounds

        try:
            check_rounds(rounds)
        except ValueError as exc:
            raise ValueError(f"routeformer: {exc}") from None
        if rounds is not None and refine != "redecode":
            raise ValueError("routeformer: rounds is the number of rounds of refine=redecode")
        self.rounds = rounds
        self.model_path = resolve(None if model is None else str(model))  # fails now, not mid-run
        self.model_spec = "default" if model is None else str(model)
        self.decode = decode
        self.refine = refine
        self.samples = samples
        self.starts = starts
        self.batch_size = batch_size
        self.device = device
        self.seed = int(seed)
        self.max_areas_override = max_areas
        if isinstance(trusted, str) and trusted.lower() in ("true", "false"):  # spec text: trusted=true
            trusted = trusted.lower() == "true"
        if not isinstance(trusted, bool):
            raise ValueError(f"routeformer: trusted must be true or false, got {trusted!r}")
        self.trusted = trusted
        self._planners: dict[str, object] = {}
        super().__init__(label)

    def options(self) -> dict:
        return {
            "model": self.model_spec,
            "decode": self.decode,
            "refine": self.refine,
            "samples": self.samples,
            "starts": self.starts,
            "batch_size": self.batch_size,
            "seed": self.seed,
            "max_areas": self.max_areas_override,
            "rounds": self.rounds,
        }

    def version(self) -> str:
        """The model file's content hash: other weights, other cached results."""
        from rf_sb3.models.weights import file_sha256

        return f"routeformer-1-{file_sha256(self.model_path)[:16]}"

    def planner(self, cost_model: str):
        """The :class:`~rf_sb3.planner.Planner` for ``cost_model`` (loaded once)."""
        if cost_model not in self._planners:
            from rf_sb3.planner import Planner

            self._planners[cost_model] = Planner.load(
                self.model_path,
                device=self.device,
                cost_model=cost_model,
                seed=self.seed,
                max_areas=self.max_areas_override,
                trusted=self.trusted,
            )
        return self._planners[cost_model]

    def max_areas(self) -> int | None:
        """The largest mission the planner takes (``None``: any size)."""
        return self.planner("transit").max_areas

    def warmup(self, mission: Mission, cost_model: str) -> None:
        self.planner(cost_model).plan([mission], **self._plan_options())

    def _plan_options(self) -> dict[str, object]:
        return dict(
            decode=self.decode,
            samples=self.samples,
            refine=self.refine,
            starts=self.starts,
            rounds=self.rounds,
        )

    def solve_one(self, mission: Mission, cost_model: str) -> MethodResult:
        return self.solve_batch([mission], cost_model)[0]

    def solve_batch(
        self, missions: Sequence[Mission], cost_model: str, progress: Callable[[int], None] | None = None
    ) -> list[MethodResult]:
        """Plan in batches of ``batch_size``; each mission's time is its batch's time / batch size."""
        planner = self.planner(cost_model)
        out: list[MethodResult] = []
        for start in range(0, len(missions), self.batch_size):
            chunk = list(missions[start : start + self.batch_size])
            t0 = time.perf_counter()
            plans = planner.plan(chunk, **self._plan_options())
            per = (time.perf_counter() - t0) / len(chunk)
            out.extend(MethodResult(p, per) for p in plans)
            if progress is not None:
                progress(len(chunk))
        return out


def factory(label: str | None = None, **options: object) -> RouteFormerMethod:
    """``make_method("routeformer:...")``: unknown options are named in the error. The table label
    is the spec followed by ``[batch B]``, so every table says its time is a batch's share."""
    valid = {
        "model",
        "decode",
        "refine",
        "samples",
        "starts",
        "batch_size",
        "device",
        "seed",
        "max_areas",
        "trusted",
        "rounds",
    }
    unknown = sorted(set(options) - valid)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for method 'routeformer'; valid: {sorted(valid)}")
    method = RouteFormerMethod(label=label, **options)  # type: ignore[arg-type]
    method.label = f"{method.label} [batch {method.batch_size}]"
    return method
