"""``Planner``: one front door for planning missions with a trained model or with a solver.

>>> planner = Planner(method="local_search")          # no model needed
>>> planner = Planner.load("runs/model.zip", trusted=True)  # your own MaskablePPO / REINFORCE zip
>>> planner = Planner.load()                           # the shipped default model (rf_sb3.models)
>>> plan = planner.plan(mission, decode="symmetry", refine="mode_dp")

Every returned :class:`envs.Plan` is built by ``envs.make_plan`` (cost parts from the geometry)
and carries in ``plan.info``: ``"waypoints"`` (the whole ``(W, 2)`` flight path in mission
coordinates, coverage patterns included, closed back to the first entry), ``"method"``
(``"policy"`` or the solver), ``"decode"``, ``"refine"``, ``"candidates"`` (plans compared) and,
for ``decode="symmetry"``, ``"transform"`` (the winning symmetry of the square).

Decoding (model planners):

* ``"greedy"``: one deterministic rollout;
* ``"sample"``: ``samples`` stochastic rollouts (default 16), the cheapest kept (by ``plan.cost``);
* ``"symmetry"``: one greedy rollout on each of the 8 symmetries of the unit square
  (:mod:`rf_sb3.symmetry`: the mission is transformed, decisions are mapped back by geometry),
  the cheapest kept; ``samples=k`` adds ``k`` sampled rollouts per symmetry.

* ``"clusters"``: for missions larger than :data:`CLUSTER_SIZE` areas, the tour is built from
  sub-missions of about that size, each ordered by the model (:mod:`rf_sb3.decompose`: k-means
  clusters of the areas, their order and every path inside them decoded by the model in the 8
  symmetries; :data:`CLUSTER_CONSTRUCTIONS` clusterings, the cheapest kept); smaller missions
  are decoded greedily as they are. Its plans have the exact modes
  of their order (the mode DP), whatever the model's heads.
* ``"local_view"``: the tour is decoded step by step, the model shown at every step only a small
  mission re-encoded around the drone (:mod:`rf_sb3.local_view`: the tour's first area, the
  current one and the :data:`LOCAL_VIEW_AREAS` unvisited areas nearest it, scaled into the unit
  square; INViT's view), so it decides at 200 areas as at 20; its plans have the exact modes
  of their order. ``"local_view_symmetry"``: the same in each of the 8 symmetries of the square,
  the cheapest tour kept (``plan.info["transform"]``).
* ``"two_stage"`` (a hybrid, for ``refine="redecode"``): the initial tour is the ``two_stage``
  solver's plan (a TSP over the centers, then the exact modes), which the model then re-decodes;
  the solver's time is part of the plan's.

``starts=k`` (``"greedy"`` and ``"symmetry"``) makes every greedy rollout a multi-start one
(POMO's inference, Kwon et al. 2020): the greedy tour, then ``k - 1`` greedy rollouts whose first
area is forced to the areas at positions ``j * n // k`` of that tour (``n`` the mission's areas, at
most ``n`` starts in all), all sharing one encoding of the mission; the cheapest is kept, so the
plan is never worse than with ``starts=1``. ``decode="symmetry", starts=4`` decodes 32 rollouts.
Such a plan's ``info["first_area"]`` is the first area its rollout was forced to (``None``: the
greedy tour won).

A model trained with solved heads (the env's ``solved_heads``: the mode DP decides the entry
corner and pattern for the order the policy chose) plans with the exact modes of each decoded
order whatever the ``decode``, so ``refine="mode_dp"`` changes nothing for it.

Refinement (any planner): ``"mode_dp"`` re-solves the modes of a plan's order exactly;
``"local_search"`` runs the solvers' local search from its order; ``"redecode"`` (model planners)
re-decodes windows of :data:`REDECODE_WINDOW` consecutive areas of the best candidate with the
model, ``rounds`` times (:mod:`rf_sb3.redecode`: LEHD's random re-construction; default
``rf_sb3.redecode.default_rounds``), keeping every improvement, after the exact modes of every
candidate. With several candidates
(``"sample"``, ``"symmetry"``) every candidate is refined and then the cheapest is kept. A
refined plan replaces its candidate only if it is not worse.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from envs import COST_MODELS, N_PATTERNS, Mission, Plan, make_plan, plans_waypoints
from rf_sb3 import symmetry
from rf_sb3.models.loading import load_model, planning_env_kwargs
from rf_sb3.policy_backend import Decisions, PolicyBackend, SB3PolicyBackend
from rf_sb3.redecode import check_rounds

if TYPE_CHECKING:  # pragma: no cover
    from rf_sb3.solvers import Problem

DECODES: tuple[str, ...] = (
    "greedy",
    "sample",
    "symmetry",
    "clusters",
    "local_view",
    "local_view_symmetry",
    "two_stage",
    "auto",
)
#: decodes whose tour is built whole (not by the model's rollouts), then refined
TOUR_DECODES: tuple[str, ...] = ("clusters", "local_view", "local_view_symmetry", "two_stage")
REFINES: tuple[str | None, ...] = (None, "mode_dp", "local_search", "redecode")
#: areas per cluster of ``decode="clusters"`` (about the size the shipped models were trained on)
CLUSTER_SIZE = 18
#: clusterings tried by ``decode="clusters"`` (the cheapest tour kept; chosen on validation missions:
#: 4 instead of 1 took the re-decoded gap from 4.1 to 3.0 % at n = 50 and 5.0 to 4.2 % at n = 100)
CLUSTER_CONSTRUCTIONS = 4
#: unvisited areas per view of ``decode="local_view"`` (sub-missions of ``k + 2`` areas)
LOCAL_VIEW_AREAS = 18
#: areas per window of ``refine="redecode"`` (sub-missions of ``window + 2`` areas)
REDECODE_WINDOW = 18
#: ``method="auto"``: the exact solver up to this many areas, local search beyond
AUTO_EXACT_MAX_N = 12
#: sampled rollouts of ``decode="sample"`` when ``samples`` is not given
DEFAULT_SAMPLES = 16
#: the largest mission ``decode="auto"`` plans with the model's own multi-start decode; larger
#: ones get the hybrid (``docs/scaling.md``: symmetry x 4 is the best decode up to about 25 areas)
AUTO_MODEL_MAX_N = 25
#: what ``decode="auto"`` does: (the largest n, ``Planner.plan`` options), the first that fits
AUTO_DECODES: tuple[tuple[float, dict[str, object]], ...] = (
    (AUTO_MODEL_MAX_N, {"decode": "symmetry", "starts": 4, "refine": "mode_dp"}),
    (float("inf"), {"decode": "two_stage", "refine": "redecode", "rounds": "fast"}),
)


def _auto_choice(n_areas: int) -> int:
    """The index in :data:`AUTO_DECODES` of a mission of ``n_areas`` areas."""
    return next(i for i, (largest, _) in enumerate(AUTO_DECODES) if n_areas <= largest)


def auto_decode(n_areas: int) -> dict[str, object]:
    """The ``Planner.plan`` options ``decode="auto"`` uses for a mission of ``n_areas`` areas."""
    return dict(AUTO_DECODES[_auto_choice(n_areas)][1])


#: relative margin of :func:`_near_the_best`: a tour's cost on the cost tensor agrees with its
#: plan's geometry cost to ``rf_sb3.solvers._common.COST_RTOL`` (1e-9), far less than this
RANK_MARGIN = 1e-5


@dataclasses.dataclass(frozen=True)
class _Job:
    """One rollout request of :meth:`Planner._decode`.

    :param mission: the mission's index in the call
    :param transform: the symmetry it is seen through (:data:`rf_sb3.symmetry.TRANSFORMS`)
    :param seen: the mission through ``transform``
    :param greedy: a greedy rollout (multi-start with ``starts > 1``), else a sampled one
    """

    mission: int
    transform: str
    seen: Mission
    greedy: bool


@dataclasses.dataclass(frozen=True)
class _Candidate:
    """One decoded rollout, mapped back to its mission's frame.

    :param job: the job that decoded it
    :param first_area: the forced first area of a multi-start rollout (``None``: a free one)
    :param order: ``(n,)`` areas in visiting order
    :param corners: ``(n,)`` entry corner of each visit
    :param patterns: ``(n,)`` pattern of each visit
    """

    job: _Job
    first_area: int | None
    order: np.ndarray
    corners: np.ndarray
    patterns: np.ndarray


def _ranking_costs(problem: Problem, candidates: list[_Candidate], exact_modes: bool) -> list[float]:
    """The cost each candidate's plan will have: its tour on the cost tensor, with the exact modes
    of its order when ``exact_modes`` (the mode DP the planner then runs; once per distinct order)."""
    from envs.mode_dp import mode_dp, tour_cost

    if not exact_modes:
        return [float(tour_cost(problem.D, c.order, c.corners * N_PATTERNS + c.patterns)) for c in candidates]
    solved: dict[bytes, float] = {}
    for c in candidates:
        order = np.ascontiguousarray(c.order, dtype=np.int64)
        if order.tobytes() not in solved:
            solved[order.tobytes()] = float(mode_dp(problem.D, order)[0])
    return [solved[np.ascontiguousarray(c.order, dtype=np.int64).tobytes()] for c in candidates]


def _near_the_best(problem: Problem, candidates: list[_Candidate], exact_modes: bool) -> list[_Candidate]:
    """The candidates of one mission whose cost is within :data:`RANK_MARGIN` of the cheapest.

    Used where a candidate's plan costs what :func:`_ranking_costs` says (no refinement, or exact
    modes refined by the mode DP), so only the near-best candidates are built as ``Plan``s and the
    cheapest of them is the cheapest of all.
    """
    if len(candidates) <= 1:
        return candidates
    costs = _ranking_costs(problem, candidates, exact_modes)
    best = min(costs)
    if best <= 0:
        return candidates
    return [c for c, cost in zip(candidates, costs) if cost <= best * (1 + RANK_MARGIN)]


def best_solver(n_areas: int) -> str:
    """The solver ``method="auto"`` uses for a mission of ``n_areas`` areas."""
    return "exact" if n_areas <= AUTO_EXACT_MAX_N else "local_search"


def _with_paths(missions: Sequence[Mission], plans: Sequence[Plan], **info: object) -> list[Plan]:
    """Copies of ``plans`` (built by ``make_plan``) whose info also holds their waypoints
    (``Plan.waypoints``, computed for all plans of the call at once)."""
    out = []
    for plan, path in zip(plans, plans_waypoints(missions, plans)):
        path.setflags(write=False)
        merged = {**plan.info, **info, "waypoints": path}
        out.append(dataclasses.replace(plan, info=merged))  # decisions and cost validated by make_plan
    return out


class Planner:
    """Plan missions with a learned policy or with a solver.

    :param method: a solver of :mod:`rf_sb3.solvers` (``"exact"``, ``"local_search"``, ``"lkh"``,
        ...), or ``"auto"`` (:func:`best_solver` by mission size); leave ``None`` with ``backend``
    :param backend: a learned planner (see :meth:`load`)
    :param cost_model: ``"transit"`` (the paper's) or ``"mission"`` (transit + coverage: the flown
        path length); what solvers optimize, and what picks the best of several candidates
    :param solver_options: extra options of the solver (see ``rf_sb3.solvers.solver_options``)
    :param seed: seed of solvers and of sampled decoding
    """

    def __init__(
        self,
        method: str | None = None,
        *,
        backend: PolicyBackend | None = None,
        cost_model: str = "transit",
        solver_options: dict | None = None,
        seed: int = 0,
    ) -> None:
        if (method is None) == (backend is None):
            raise ValueError("give exactly one of method= (a solver) or backend= (a model; see Planner.load)")
        if cost_model not in COST_MODELS:
            raise ValueError(f"unknown cost_model {cost_model!r}; choose one of {list(COST_MODELS)}")
        if method is not None and method != "auto":
            from rf_sb3.solvers import SOLVERS, solver_names

            if method not in SOLVERS:
                raise ValueError(f"unknown method {method!r}; choose 'auto' or one of {solver_names()}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.method = method
        self.backend = backend
        self.cost_model = cost_model
        self.solver_options = dict(solver_options or {})
        self.seed = int(seed)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike | None = None,
        *,
        algo: str | None = None,
        device: str = "cpu",
        env_kwargs: dict | None = None,
        cost_model: str = "transit",
        seed: int = 0,
        max_areas: int | None = None,
        trusted: bool = False,
    ) -> Planner:
        """A planner around a trained model: a shipped one by name, or a model zip.

        :param path: ``None``: the default shipped model (``rf_sb3.models.DEFAULT_MODEL``); a
            shipped model's name (``"dense"``; see ``rf_sb3.models.shipped_names()``); or a
            ``.zip``: a ``MaskablePPO`` / ``REINFORCE`` checkpoint or a weights-only zip
        :param algo: ``"maskable_ppo"`` or ``"reinforce"`` (default: detected)
        :param device: torch device (``"cpu"``, ``"cuda"``, ``"auto"``)
        :param env_kwargs: env keyword arguments the model was trained with (e.g. ``fixed_heads``,
            ``solved_heads``); default: those stored with a weights-only model, else the episode
            options a REINFORCE / Imitation checkpoint saved, else none
        :param cost_model: see the class
        :param seed: see the class
        :param max_areas: an optional cap: refuse missions of more areas (e.g. to bound memory
            on a small onboard computer); ``None``: plan missions of any size. A model plans any
            size with the same weights (its policy is rebuilt for a batch larger than it was
            built for, :class:`~rf_sb3.policy_backend.SB3PolicyBackend`); its encoder graph (dense
            or k-NN, ``policy_kwargs["knn"]``) is the model's own
        :param trusted: ``path`` is a training checkpoint you trust (SB3 unpickles it, which can run
            code: :func:`~rf_sb3.models.loading.load_model`); weights-only zips need no trust
        :raises ModelNotFoundError: no such file, or no shipped model of that name
        :raises ValueError: for a ``max_areas`` that is not a positive integer, a malformed model
            file, or a checkpoint without ``trusted=True`` (``UntrustedCheckpointError``)
        """
        model = load_model(path, algo=algo, device=device, trusted=trusted)
        if env_kwargs is None:  # a weights-only model's, else what an algorithm saved of its env
            env_kwargs = planning_env_kwargs(model)
        backend = SB3PolicyBackend(model, env_kwargs=env_kwargs, max_areas=max_areas)
        return cls(backend=backend, cost_model=cost_model, seed=seed)

    @property
    def max_areas(self) -> int | None:
        """The largest mission this planner accepts (``None``: any size; solvers and uncapped models)."""
        return None if self.backend is None else self.backend.max_areas

    def __repr__(self) -> str:
        what = f"method={self.method!r}" if self.backend is None else f"model(max_areas={self.max_areas})"
        return f"Planner({what}, cost_model={self.cost_model!r})"

    # ------------------------------------------------------------------ planning
    def plan(
        self,
        mission: Mission | Sequence[Mission],
        decode: str = "greedy",
        samples: int | None = None,
        refine: str | None = None,
        starts: int = 1,
        rounds: int | str | None = None,
    ) -> Plan | list[Plan]:
        """Plan one mission (returns a :class:`Plan`) or a sequence of them (returns a list).

        :param mission: a mission or a sequence of missions
        :param decode: ``"greedy"``, ``"sample"``, ``"symmetry"``, ``"clusters"``, ``"local_view"``,
            ``"local_view_symmetry"`` or ``"two_stage"``
            (model planners; solvers: ``"greedy"``), or ``"auto"``: the recommended decode by
            mission size (:func:`auto_decode`: symmetry x 4 starts + ``mode_dp`` up to
            :data:`AUTO_MODEL_MAX_N` areas, else the hybrid ``two_stage`` + ``redecode`` with
            ``rounds="fast"``; it sets ``refine``, ``starts`` and ``rounds`` itself; solver
            planners: ``"greedy"``)
        :param samples: sampled rollouts per mission for ``"sample"`` (default
            :data:`DEFAULT_SAMPLES`); for ``"symmetry"``, sampled rollouts per symmetry in addition
            to its greedy one (default none); unused by ``"greedy"``
        :param refine: ``None``, ``"mode_dp"``, ``"local_search"`` or ``"redecode"`` (model planners)
        :param starts: greedy rollouts per mission (and symmetry): the greedy one and ``starts - 1``
            with forced first areas taken from its tour (model planners, ``"greedy"`` and
            ``"symmetry"``; at most the mission's number of areas are used)
        :param rounds: rounds of ``refine="redecode"`` (``None``: ``rf_sb3.redecode.default_rounds``;
            ``"fast"``: ``rf_sb3.redecode.fast_rounds``, ``max(2, ceil(n / 25))``)
        :raises ValueError: naming the bad argument or the mission the model cannot take
        """
        single = isinstance(mission, Mission)
        missions = [mission] if single else list(mission)
        for b, m in enumerate(missions):
            if not isinstance(m, Mission):
                raise ValueError(f"mission {b}: expected an envs.Mission, got {type(m).__name__}")
        if decode not in DECODES:
            raise ValueError(f"unknown decode {decode!r}; choose one of {list(DECODES)}")
        if decode == "auto":
            return self._plan_auto(missions, single, samples, refine, starts, rounds)
        if refine not in REFINES:
            raise ValueError(f"unknown refine {refine!r}; choose one of {list(REFINES)}")
        if samples is not None and (
            isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1
        ):
            raise ValueError(f"samples must be a positive integer, got {samples!r}")
        if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
            raise ValueError(f"starts must be a positive integer, got {starts!r}")
        if starts > 1 and decode in ("sample", *TOUR_DECODES):
            raise ValueError(
                "starts > 1 needs decode='greedy' or 'symmetry' (multi-start rollouts are greedy)"
            )
        check_rounds(rounds)
        if rounds is not None and refine != "redecode":
            raise ValueError("rounds= is the number of rounds of refine='redecode'")
        if refine == "redecode" and self.backend is None:
            raise ValueError(
                "refine='redecode' needs a model (Planner.load); solver planners cannot re-decode"
            )
        if starts > 1 and self.backend is None:
            raise ValueError("starts > 1 needs a model (Planner.load); solver planners plan one tour")
        if decode == "greedy" or (samples is None and decode == "symmetry"):
            samples = 0
        elif samples is None:
            samples = DEFAULT_SAMPLES
        if self.backend is None:
            if decode != "greedy":
                raise ValueError(
                    f"decode={decode!r} needs a model (Planner.load); solver planners only decode 'greedy'"
                )
            plans = [self._solve(m) for m in missions]
        else:
            self.backend.check_fits(missions)
            if decode in TOUR_DECODES:
                plans = self._tour_decode(missions, decode, refine, rounds)
            else:
                plans = self._decode(missions, decode, int(samples), refine, int(starts), rounds)
        if self.backend is None and refine is not None:
            plans = [self._refine_all(m, [p], refine)[0] for m, p in zip(missions, plans)]
        out = _with_paths(missions, plans, refine=refine)
        return out[0] if single else out

    def _plan_auto(
        self,
        missions: list[Mission],
        single: bool,
        samples: int | None,
        refine: str | None,
        starts: int,
        rounds: int | str | None,
    ) -> Plan | list[Plan]:
        """``decode="auto"``: each mission with :func:`auto_decode`'s options for its size (the
        missions of one choice planned together); each plan's ``info["auto"]`` holds the options used."""
        if self.backend is None:  # a solver plans one way: "auto" is "greedy", with the options given
            plans = self.plan(missions, "greedy", samples, refine, starts, rounds)
            return plans[0] if single else plans
        given = {
            "samples": samples,
            "refine": refine,
            "rounds": rounds,
            "starts": None if starts == 1 else starts,
        }
        fixed = [name for name, value in given.items() if value is not None]
        if fixed:
            raise ValueError(
                f"decode='auto' chooses its own options; do not give {fixed} with it (or name a decode, "
                "e.g. decode='symmetry', to set them)"
            )
        groups: dict[int, list[int]] = {}
        for b, m in enumerate(missions):
            groups.setdefault(_auto_choice(m.n_areas), []).append(b)
        out: list[Plan | None] = [None] * len(missions)
        for choice, rows in groups.items():
            options = dict(AUTO_DECODES[choice][1])
            for b, plan in zip(rows, self.plan([missions[b] for b in rows], **options)):
                out[b] = dataclasses.replace(plan, info={**plan.info, "auto": dict(options)})
        return out[0] if single else out  # type: ignore[return-value]

    def _solve(self, mission: Mission) -> Plan:
        from rf_sb3.solvers import solve

        method = best_solver(mission.n_areas) if self.method == "auto" else self.method
        options = {"cost_model": self.cost_model, "seed": self.seed, **self.solver_options}
        plan = solve(mission, method, **options)  # priced by the geometry in self.cost_model
        info = {"solver": dict(plan.info), "method": method, "decode": "greedy", "candidates": 1}
        return dataclasses.replace(plan, info=info)

    def _decode(
        self,
        missions: list[Mission],
        decode: str,
        samples: int,
        refine: str | None,
        n_starts: int = 1,
        rounds: int | str | None = None,
    ) -> list[Plan]:
        """All rollouts of all missions in one batched backend call per decoding kind; every
        candidate is refined (when asked), then each mission's cheapest is kept."""
        from rf_sb3.solvers import make_problem

        assert self.backend is not None
        names = list(symmetry.TRANSFORMS) if decode == "symmetry" else ["identity"]
        jobs: list[_Job] = []
        for b, m in enumerate(missions):
            for name in names:
                seen = symmetry.transform_mission(m, name)
                if decode in ("greedy", "symmetry"):
                    jobs.append(_Job(b, name, seen, True))
                if decode != "greedy":
                    jobs.extend(_Job(b, name, seen, False) for _ in range(samples))
        n_greedy = sum(j.greedy for j in jobs)
        self.backend.check_memory(missions, max(n_greedy * n_starts, len(jobs) - n_greedy))
        candidates: list[list[_Candidate]] = [[] for _ in missions]
        for job, rollouts in zip(jobs, self._play_jobs(jobs, n_starts)):
            for j, d in enumerate(rollouts):  # j > 0: a multi-start rollout with a forced first area
                order, corners, patterns = symmetry.map_decisions_back(
                    missions[job.mission], job.seen, job.transform, d.order, d.corners, d.patterns
                )
                first_area = int(order[0]) if j > 0 else None
                candidates[job.mission].append(_Candidate(job, first_area, order, corners, patterns))
        # a model with solved heads: every candidate's modes are the exact DP's for its order
        exact_modes = bool(self.backend.solved_heads)
        redecode = refine == "redecode"
        # the candidates' costs are final when nothing is refined beyond the exact modes
        final = refine is None or (exact_modes and refine == "mode_dp")
        # one cost tensor per mission for the ranking, every exact-modes step and the re-decoding
        needed = [exact_modes or redecode or (final and len(cands) > 1) for cands in candidates]
        problems = [make_problem(m, self.cost_model) if need else None for m, need in zip(missions, needed)]
        out = []
        for b, m in enumerate(missions):
            kept = _near_the_best(problems[b], candidates[b], exact_modes) if final else candidates[b]
            plans = [self._candidate_plan(m, c, decode, n_starts) for c in kept]
            if exact_modes or redecode:  # "redecode": every candidate's exact modes, then the best re-decoded
                plans = self._refine_all(m, plans, "mode_dp", problems[b])
            if not final and not redecode:
                plans = self._refine_all(m, plans, refine)
            plan = min(plans, key=lambda p: p.cost)  # the first of equal costs, in job order
            info = {**plan.info, "candidates": len(candidates[b])}
            if decode != "symmetry":
                info.pop("transform")
            out.append(dataclasses.replace(plan, info=info))
        return self._redecode(missions, out, rounds, problems) if redecode else out  # type: ignore[arg-type]

    def _candidate_plan(self, mission: Mission, candidate: _Candidate, decode: str, n_starts: int) -> Plan:
        """The plan of a decoded candidate, priced in the planner's cost model."""
        job = candidate.job
        info = {"method": "policy", "decode": decode, "transform": job.transform, "greedy": job.greedy}
        if n_starts > 1 and job.greedy:
            info["first_area"] = candidate.first_area  # None: the greedy tour, else its forced first area
        return make_plan(
            mission, candidate.order, candidate.corners, candidate.patterns, self.cost_model, info=info
        )

    def _tour_decode(
        self, missions: list[Mission], decode: str, refine: str | None, rounds: int | str | None
    ) -> list[Plan]:
        """``decode="clusters"`` (tours built from model-ordered clusters), ``"local_view"`` /
        ``"local_view_symmetry"`` (tours decoded on local views) or ``"two_stage"`` (the solver's
        tours), with the exact modes of their orders, then refined."""
        from rf_sb3.decompose import best_cluster_orders
        from rf_sb3.solvers import exact_modes_plan, make_problem
        from rf_sb3.solvers.two_stage import two_stage_order

        assert self.backend is not None
        problems = [make_problem(m, self.cost_model) for m in missions]
        transforms: list[str] = []  # the symmetry of each local_view_symmetry tour
        if decode == "clusters":
            Ds = [p.D for p in problems]
            orders = best_cluster_orders(self.backend, missions, Ds, CLUSTER_SIZE, CLUSTER_CONSTRUCTIONS)
        elif decode in ("local_view", "local_view_symmetry"):
            orders, transforms = self._local_view_orders(missions, problems, decode == "local_view_symmetry")
        else:  # the two_stage solver's tours, on the cost tensors built above (not built twice)
            orders = [two_stage_order(m.centers, p.D, seed=self.seed)[0] for m, p in zip(missions, problems)]
        infos = [{"method": "policy", "decode": decode, "candidates": 1} for _ in missions]
        if decode == "local_view_symmetry":
            infos = [{**info, "candidates": 8, "transform": t} for info, t in zip(infos, transforms)]
        plans = [
            exact_modes_plan(m, p, order, info=info)
            for m, p, order, info in zip(missions, problems, orders, infos)
        ]
        if refine == "redecode":
            return self._redecode(missions, plans, rounds, problems)
        if refine == "local_search":
            return [self._local_search_from(m, p) for m, p in zip(missions, plans)]
        return plans  # already with the exact modes: "mode_dp" changes nothing

    def _local_view_orders(
        self, missions: list[Mission], problems: Sequence[Problem], all_symmetries: bool
    ) -> tuple[list[np.ndarray], list[str]]:
        """Each mission's local-view tour (:class:`~rf_sb3.local_view.LocalViewDecoder`), or with
        ``all_symmetries`` the cheapest (exact modes) of its tours in the 8 symmetries of the square
        (area indices are kept, so the orders apply to the mission as they are), all decoded together;
        and the symmetry each came from."""
        from envs.mode_dp import mode_dp
        from rf_sb3.local_view import LocalViewDecoder

        assert self.backend is not None
        names = list(symmetry.TRANSFORMS) if all_symmetries else ["identity"]
        seen = [symmetry.transform_mission(m, name) for m in missions for name in names]
        found = LocalViewDecoder(self.backend, LOCAL_VIEW_AREAS).orders(seen)
        orders, chosen = [], []
        for b, problem in enumerate(problems):
            mine = found[b * len(names) : (b + 1) * len(names)]
            costs = [mode_dp(problem.D, order)[0] for order in mine] if len(mine) > 1 else [0.0]
            best = int(np.argmin(costs))
            orders.append(mine[best])
            chosen.append(names[best])
        return orders, chosen

    def _redecode(
        self,
        missions: list[Mission],
        plans: list[Plan],
        rounds: int | str | None,
        problems: Sequence[Problem],
    ) -> list[Plan]:
        """``refine="redecode"`` of one plan per mission (``problems``: each mission's, built by the
        caller), all missions' windows decoded together."""
        from rf_sb3.redecode import SegmentRedecoder
        from rf_sb3.solvers import to_plan

        assert self.backend is not None
        redecoder = SegmentRedecoder(self.backend, window=REDECODE_WINDOW, cost_model=self.cost_model)
        orders = [p.order for p in plans]
        tensors = [p.D for p in problems]
        results = redecoder.improve(missions, orders, rounds=rounds, seed=self.seed, cost_tensors=tensors)
        out = []
        for m, problem, plan, res in zip(missions, problems, plans, results):
            if res.cost > plan.cost:  # never worse than the plan it started from
                out.append(plan)
                continue
            info = {**plan.info, "unrefined_cost": plan.cost, "rounds": res.rounds, "accepted": res.accepted}
            out.append(to_plan(m, problem, res.order, res.modes, info=info))
        return out

    def _play_jobs(self, jobs: list[_Job], n_starts: int) -> list[list[Decisions]]:
        """Each job's rollouts: greedy jobs in one backend call (multi-start with ``n_starts > 1``:
        the greedy rollout first), sampled ones in another (seeded, in a fork of torch's RNG)."""
        assert self.backend is not None
        results: list[list[Decisions]] = [[] for _ in jobs]
        for greedy in (True, False):
            idx = [t for t, j in enumerate(jobs) if j.greedy == greedy]
            if not idx:
                continue
            seen = [jobs[t].seen for t in idx]
            if greedy and n_starts > 1:
                groups = self.backend.rollout_multistart(seen, n_starts)
            elif greedy:
                groups = [[d] for d in self.backend.rollout(seen, deterministic=True)]
            else:
                import torch

                with torch.random.fork_rng():  # seeded sampling without touching the global RNG
                    torch.manual_seed(self.seed)
                    groups = [[d] for d in self.backend.rollout(seen, deterministic=False)]
            for t, g in zip(idx, groups):
                results[t] = list(g)
        return results

    def _refine_all(
        self, mission: Mission, plans: list[Plan], refine: str, problem: Problem | None = None
    ) -> list[Plan]:
        """Each plan refined (kept as it is where refining would make it worse).

        ``"mode_dp"`` solves the modes of each distinct order exactly on ``problem`` (the mission's,
        :func:`rf_sb3.solvers.make_problem` in the planner's cost model; built here when ``None``);
        ``"local_search"`` starts one search per plan.
        """
        if refine != "mode_dp":
            return [self._local_search_from(mission, p) for p in plans]
        from rf_sb3.solvers import exact_modes_plan, make_problem

        if problem is None:
            problem = make_problem(mission, self.cost_model)
        solved: dict[bytes, Plan] = {}
        out = []
        for p in plans:
            order = np.ascontiguousarray(p.order, dtype=np.int64)
            key = order.tobytes()
            if key not in solved:
                solved[key] = exact_modes_plan(mission, problem, order)
            better = solved[key]
            if better.cost > p.cost:
                out.append(p)
                continue
            out.append(dataclasses.replace(better, info={**p.info, "unrefined_cost": p.cost}))
        return out

    def _local_search_from(self, mission: Mission, plan: Plan) -> Plan:
        """The solvers' local search started from a plan's order (the plan itself if that is worse).

        Every plan of this planner is priced in its cost model, so ``plan.cost`` is compared as it is.
        """
        from rf_sb3.solvers import solve

        better = solve(
            mission, "local_search", initial_order=plan.order, cost_model=self.cost_model, seed=self.seed
        )
        if better.cost > plan.cost:
            return plan
        return dataclasses.replace(better, info={**plan.info, "unrefined_cost": plan.cost})
