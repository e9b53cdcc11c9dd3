"""Batched dynamics of the coverage-routing env: ``B`` missions stepped by one set of numpy calls.

:class:`CoverageBatch` is the only implementation of the env's dynamics. The single Gymnasium env
is a batch of one, the VecEnv a batch of ``num_envs``, the PettingZoo view a batch of one in
sequential mode, so their dynamics are identical by construction. There is no Python loop over
missions anywhere except where Python objects per finished episode are wanted (the ``Plan`` and
``Mission`` of :meth:`CoverageBatch.finished`).

Shapes: ``B`` missions, ``N = max_areas``, ``K`` corners, ``P`` patterns, ``H`` heads in the cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs.config import EnvConfig, table_shape
from envs.generators import make_corners
from envs.geometry import N_PATTERNS, exits_and_lengths
from envs.mission import Mission
from envs.plan import Plan


class BatchState:
    """Arrays of a batch of missions: float64 geometry and the dynamic state.

    Geometry (per mission, set at reset): ``corners (B, N, K, 2)``, ``centers (B, N, 2)``,
    ``area_mask (B, N)``, ``n (B,)``, ``widths (B,)``, ``entry_points (B, N, K, 2)``,
    ``exit_points (B, N, K, P, 2)``, ``lengths (B, N, K, P)`` (coverage lengths as
    :func:`envs.mode_geometry` gives them for the cost model: zeros in ``"tsp"``), and
    ``coverage_counts`` (whether the cost counts them: cost model ``"mission"``). ``entry_points``
    is the ``corners`` array itself except in ``"tsp"`` (the centers).

    Dynamic: ``visited (B, N)``, ``step (B,)`` areas visited, ``t (B,)`` env steps taken,
    ``current (B, 2)``, ``first_entry (B, 2)``, ``first_area``/``last_area (B,)`` (``-1`` before
    the first visit), ``pos (B,)`` the cycle position of the head to decide (sequential mode),
    ``pending (B, H)`` the choices of the current cycle (``-1`` until made), ``decisions (B, N, H)``
    the choices of every visit so far, and the pending visit ``visit_area (B,)``,
    ``visit_entry (B, 2)``, ``visit_exit (B, 2)``, ``visit_cover (B,)`` that the heads fill.
    """

    def __init__(self, num: int, config: EnvConfig, cycle: Sequence[str]) -> None:
        b, n, k, p, h = num, config.max_areas, config.n_corners, N_PATTERNS, len(cycle)
        self.cycle: tuple[str, ...] = tuple(cycle)
        self.n = np.zeros(b, dtype=np.int64)
        self.widths = np.full(b, config.sweep_width)
        self.corners = np.zeros((b, n, k, 2))
        self.centers = np.zeros((b, n, 2))
        self.area_mask = np.zeros((b, n), dtype=bool)
        self.entry_points = np.zeros((b, n, k, 2)) if config.cost_model == "tsp" else self.corners
        self.exit_points = np.zeros((b, n, k, p, 2))
        self.lengths = np.zeros((b, n, k, p))
        self.coverage_counts = config.cost_model == "mission"
        self.missions = np.full(b, None, dtype=object)  # given Mission objects (None: generated)
        self.visited = np.zeros((b, n), dtype=bool)
        self.step = np.zeros(b, dtype=np.int64)
        self.t = np.zeros(b, dtype=np.int64)
        self.current = np.zeros((b, 2))
        self.first_entry = np.zeros((b, 2))
        self.first_area = np.full(b, -1, dtype=np.int64)
        self.last_area = np.full(b, -1, dtype=np.int64)
        self.pos = np.zeros(b, dtype=np.int64)
        self.pending = np.full((b, h), -1, dtype=np.int64)
        self.decisions = np.full((b, n, h), -1, dtype=np.int64)
        self.visit_area = np.zeros(b, dtype=np.int64)
        self.visit_entry = np.zeros((b, 2))
        self.visit_exit = np.zeros((b, 2))
        self.visit_cover = np.zeros(b)
        self.tables: dict[str, np.ndarray] = {}


def _norm2(d: np.ndarray) -> np.ndarray:
    """``(..., 2) -> (...)`` Euclidean norm, the same arithmetic as ``np.linalg.norm(d, axis=-1)``."""
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def _any_middle(a: np.ndarray) -> np.ndarray:
    """``(R, N, *mid, n) -> (R, N, n)``: any over the middle axes (a loop of ors: numpy's reduction
    over a middle axis is several times slower)."""
    flat = a.reshape(a.shape[0], a.shape[1], -1, a.shape[-1])
    out = flat[:, :, 0].copy()
    for j in range(1, flat.shape[2]):
        out |= flat[:, :, j]
    return out


def _count_axis1(a: np.ndarray) -> np.ndarray:
    """``(R, N, n) bool -> (R, n)`` int64 count over axis 1 (a loop of adds, as :func:`_any_middle`)."""
    out = a[:, 0].astype(np.int64)
    for j in range(1, a.shape[1]):
        out += a[:, j]
    return out


class CoverageBatch:
    """The env dynamics for ``num`` missions at once.

    :param num: batch size ``B``
    :param config: validated configuration
    """

    def __init__(self, num: int, config: EnvConfig) -> None:
        self.num = int(num)
        self.config = config
        self.heads = config.make_heads()
        self.names = tuple(h.name for h in self.heads)
        self.sizes = np.array([h.n_actions() for h in self.heads], dtype=np.int64)
        self.fixed = {self.names.index(k): v for k, v in config.fixed_heads.items()}
        self.free = [h for h in range(len(self.heads)) if h not in self.fixed]
        # next free cycle position after each position (len(heads): the cycle is complete)
        self._next_free = [
            next((j for j in self.free if j > h), len(self.heads)) for h in range(len(self.heads))
        ]
        self.joint = config.mode == "joint"
        self.state = BatchState(self.num, config, self.names)
        self._rows = np.arange(self.num)
        self._union: dict[int, np.ndarray] = {}  # head -> (B, N, n_h) valid actions per area
        self._counts: dict[int, np.ndarray] = {}  # head -> (B, n_h) unvisited areas allowing each action
        self._static: dict[str, np.ndarray] = {}
        self._head_eye = np.eye(len(self.heads), dtype=np.int8)

    # ================================================================== reset
    def generate(self, rows: np.ndarray, rng: np.random.Generator) -> None:
        """Load freshly generated missions (``config.regime``, ``config.n_areas``) into ``rows``."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return
        cfg = self.config
        corners = make_corners(cfg.regime, cfg.n_areas, rows.size, rng)
        if cfg.n_areas < cfg.max_areas:
            pad = np.zeros((rows.size, cfg.max_areas, cfg.n_corners, 2))
            pad[:, : cfg.n_areas] = corners
            corners = pad
        self.load(rows, corners, np.full(rows.size, cfg.n_areas), np.full(rows.size, cfg.sweep_width), None)

    def check_missions(self, missions: Sequence[Mission]) -> None:
        """Check that given missions fit this env.

        :raises ValueError: naming the mission that does not fit (not a Mission, wrong ``K``, too many areas)
        """
        cfg = self.config
        for i, m in enumerate(missions):
            if not isinstance(m, Mission):
                raise ValueError(f"mission {i}: expected an envs.Mission, got {type(m).__name__}")
            if m.n_corners != cfg.n_corners:
                raise ValueError(
                    f"mission {i}: has K={m.n_corners} corners per area; this env needs K={cfg.n_corners}"
                )
            if m.n_areas > cfg.max_areas:
                raise ValueError(f"mission {i}: has {m.n_areas} areas, more than max_areas={cfg.max_areas}")

    def load_missions(self, rows: np.ndarray, missions: Sequence[Mission]) -> None:
        """Load given missions into ``rows`` (checked first: nothing changes on error).

        :raises ValueError: naming the mission that does not fit this env
        """
        rows = np.asarray(rows, dtype=np.int64)
        cfg = self.config
        self.check_missions(missions)
        corners = np.zeros((rows.size, cfg.max_areas, cfg.n_corners, 2))
        for i, m in enumerate(missions):
            corners[i, : m.n_areas] = m.corners
        n = np.array([m.n_areas for m in missions], dtype=np.int64)
        widths = np.array([m.sweep_width for m in missions], dtype=np.float64)
        given = np.empty(rows.size, dtype=object)
        given[:] = list(missions)
        self.load(rows, corners, n, widths, given)

    def load(
        self,
        rows: np.ndarray,
        corners: np.ndarray,
        n: np.ndarray,
        widths: np.ndarray,
        missions: np.ndarray | None,
    ) -> None:
        """Reset ``rows`` to the start of new missions.

        :param rows: ``(R,)`` batch rows
        :param corners: ``(R, N, K, 2)`` valid corners, zeros beyond each mission's ``n``
        :param n: ``(R,)`` real areas per mission
        :param widths: ``(R,)`` sweep widths
        :param missions: ``(R,)`` object array of the given Mission objects, or ``None`` (generated)
        """
        s, cfg = self.state, self.config
        big_n = cfg.max_areas
        whole = rows.size == self.num and np.array_equal(rows, self._rows)
        sel = slice(None) if whole else rows  # plain copies instead of scatters for the whole batch
        area_mask = np.arange(big_n) < n[:, None]
        centers = corners[..., 0, :].copy()  # = corners.mean(axis=-2), the same additions in order
        for k in range(1, corners.shape[-2]):
            centers += corners[..., k, :]
        centers /= corners.shape[-2]
        s.n[sel] = n
        s.widths[sel] = widths
        s.corners[sel] = corners
        s.centers[sel] = centers
        s.area_mask[sel] = area_mask
        if cfg.cost_model == "tsp":  # areas as points
            s.entry_points[sel] = centers[:, :, None, :]
            s.exit_points[sel] = centers[:, :, None, None, :]
            s.lengths[sel] = 0.0
        else:  # entry_points is the corners array
            if whole and area_mask.all():  # the hot path: straight into the state arrays
                exits_and_lengths(corners, widths[:, None], out=(s.exit_points, s.lengths))
            else:  # only the real areas: padded ones are not polygons
                exits = np.zeros((*corners.shape[:-1], N_PATTERNS, 2))
                lengths = np.zeros((*corners.shape[:-1], N_PATTERNS))
                real_widths = np.broadcast_to(widths[:, None], area_mask.shape)[area_mask]
                exits[area_mask], lengths[area_mask] = exits_and_lengths(corners[area_mask], real_widths)
                s.exit_points[sel] = exits
                s.lengths[sel] = lengths
        s.missions[sel] = missions
        s.visited[sel] = False
        s.step[sel] = 0
        s.t[sel] = 0
        s.current[sel] = 0.0
        s.first_entry[sel] = 0.0
        s.first_area[sel] = -1
        s.last_area[sel] = -1
        s.pos[sel] = 0
        s.pending[sel] = -1
        s.decisions[sel] = -1
        self._load_tables(rows, sel, area_mask)
        self._refresh_static(rows, whole)

    def _load_tables(self, rows: np.ndarray, sel: np.ndarray | slice, area_mask: np.ndarray) -> None:
        """Conditional mask tables of the heads after the first, and their per-area unions."""
        s = self.state
        chain = None
        for h, head in enumerate(self.heads):
            if h == 0:
                continue
            shape = (rows.size, *table_shape(self.heads, h))
            table = np.broadcast_to(head.table(s, rows, shape), shape)
            real = area_mask.reshape(area_mask.shape + (1,) * (len(shape) - 2))
            table = table & real
            if h in self.fixed:
                only = np.zeros(shape[-1], dtype=bool)
                only[self.fixed[h]] = True
                table = table & only
            if head.name not in s.tables:
                s.tables[head.name] = np.zeros((self.num, *shape[1:]), dtype=bool)
                self._union[h] = np.zeros((self.num, shape[1], shape[-1]), dtype=bool)
                self._counts[h] = np.zeros((self.num, shape[-1]), dtype=np.int64)
            s.tables[head.name][sel] = table
            # valid when some valid choice of the heads in between leads to it
            chain = table if chain is None else chain[..., None] & table
            self._union[h][sel] = union = _any_middle(chain)
            self._counts[h][sel] = _count_axis1(union)

    def _static_arrays(self, sel: np.ndarray | slice) -> dict[str, np.ndarray]:
        """Observation arrays that change only at reset, for the rows ``sel``."""
        s = self.state
        out = {
            "corners": s.corners[sel].astype(np.float32),
            "centers": s.centers[sel].astype(np.float32),
            "exits": s.exit_points[sel].astype(np.float32),
            "lengths": s.lengths[sel].astype(np.float32),
            "area_mask": s.area_mask[sel].view(np.int8).copy(),
        }
        for head in self.heads:
            if head.mask_key is not None:
                out[head.mask_key] = s.tables[head.name][sel].view(np.int8).copy()
        return out

    def _refresh_static(self, rows: np.ndarray, whole: bool) -> None:
        """Rebuild the static observation arrays after loading ``rows``, copy-on-write.

        Arrays handed out earlier (observations, ``terminal_observation``) are never modified.
        """
        if whole or not self._static:
            self._static = self._static_arrays(slice(None))  # rows never loaded yet are zeros
            return
        new = {}
        for key, arr in self._static_arrays(rows).items():
            new[key] = self._static[key].copy()
            new[key][rows] = arr
        self._static = new

    # ================================================================== masks and observations
    def _choices(self, rows: np.ndarray, upto: int) -> dict[str, np.ndarray]:
        """Pending choices of the heads before cycle position ``upto`` (sequential mode)."""
        return {self.names[j]: self.state.pending[rows, j] for j in range(upto)}

    def masks(self) -> np.ndarray:
        """Action masks as sb3-contrib expects them.

        :return: joint mode ``(B, sum n_h)`` bool, the flat ``[area | corner | pattern]`` mask
            (later heads: the union over the valid areas); sequential mode ``(B, max n_h)`` bool,
            the current head's mask given the pending choices
        """
        s = self.state
        if self.joint:
            parts = [s.area_mask & ~s.visited]
            parts += [self._counts[h] > 0 for h in range(1, len(self.heads))]
            return np.concatenate(parts, axis=1)
        out = np.zeros((self.num, int(self.sizes.max())), dtype=bool)
        for h in self.free:
            rows = self._rows if len(self.free) == 1 else np.flatnonzero(s.pos == h)
            if rows.size:
                out[rows, : self.sizes[h]] = self.heads[h].mask(s, rows, self._choices(rows, h))
        return out

    def observe(self) -> dict[str, np.ndarray]:
        """Batched observation (``docs/observation.md``), one fresh array per dynamic key.

        :return: key -> ``(B, ...)`` array
        """
        s = self.state
        obs = dict(self._static)
        obs["visited"] = s.visited.astype(np.int8)
        obs["current"] = s.current.astype(np.float32)
        obs["first_area"] = s.first_area[:, None].astype(np.float32)
        obs["last_area"] = s.last_area[:, None].astype(np.float32)
        obs["step"] = s.step[:, None].astype(np.float32)
        obs["action_mask"] = self.masks().view(np.int8)
        if not self.joint:
            obs["head"] = self._head_eye[s.pos]
            for j, head in enumerate(self.heads[:-1]):
                obs[head.pending_key] = s.pending[:, j, None].astype(np.float32)
        return obs

    # ================================================================== actions
    def as_actions(self, actions: np.ndarray) -> np.ndarray:
        """Check and convert actions: ``(B, H)`` (joint) or ``(B,)`` (sequential) int64.

        :raises ValueError: for a wrong shape or non-integer values
        """
        a = np.asarray(actions)
        shape = (self.num, len(self.heads)) if self.joint else (self.num,)
        if a.shape != shape:
            if a.shape == (*shape, 1):  # e.g. a Discrete action predicted as shape (1,)
                a = a[..., 0]
            else:
                what = f"({len(self.heads)},) [" + ", ".join(self.names) + "]" if self.joint else "a scalar"
                raise ValueError(f"action must have shape {shape} ({what} per env), got {np.shape(actions)}")
        if not np.issubdtype(a.dtype, np.integer):
            if a.dtype == bool or not np.issubdtype(a.dtype, np.number):
                raise ValueError(f"actions must be integers, got dtype {a.dtype}")
            if not np.all(np.isfinite(a)) or np.any(np.mod(a, 1) != 0):
                bad = np.argwhere(~np.isfinite(a) | (np.mod(np.nan_to_num(a), 1) != 0))[0]
                raise ValueError(
                    f"actions must be integers, got {a[tuple(bad)]!r} at {tuple(int(i) for i in bad)}"
                )
        return a.astype(np.int64, copy=False)

    def check(self, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which rows' actions are valid.

        :param act: from :meth:`as_actions`
        :return: ``ok (B,)`` bool and ``fail (B,)``, the cycle position of the first invalid head
            (``-1``: valid)
        """
        s = self.state
        ok = np.ones(self.num, dtype=bool)
        fail = np.full(self.num, -1, dtype=np.int64)
        if self.joint:
            choices: dict[str, np.ndarray] = {}
            for h, head in enumerate(self.heads):
                v = act[:, h]
                good = (v >= 0) & (v < self.sizes[h])
                vc = np.where(good, v, 0)
                choices[head.name] = vc
                good &= head.allowed(s, self._rows, choices, vc)
                fail[ok & ~good] = h
                ok &= good
            return ok, fail
        for h in self.free:
            rows = self._rows if len(self.free) == 1 else np.flatnonzero(s.pos == h)
            if not rows.size:
                continue
            v = act[rows]
            good = (v >= 0) & (v < self.sizes[h])
            vc = np.where(good, v, 0)
            choices = self._choices(rows, h)
            choices[self.names[h]] = vc
            good &= self.heads[h].allowed(s, rows, choices, vc)
            ok[rows] = good
            fail[rows[~good]] = h
        return ok, fail

    def describe(self, row: int, act: np.ndarray, h: int) -> str:
        """Error message for head ``h`` of ``row``: ``"head 'area': index 7 is already visited"``."""
        s = self.state
        head = self.heads[h]
        if self.joint:
            choices = {self.names[j]: int(act[row, j]) for j in range(h)}
            value = int(act[row, h])
        else:
            choices = {self.names[j]: int(s.pending[row, j]) for j in range(h)}
            value = int(act[row])
        if not 0 <= value < self.sizes[h]:
            why = f"is out of range [0, {self.sizes[h]})"
        elif h in self.fixed:
            why = f"is masked (head {head.name!r} is fixed to {self.fixed[h]})"
        else:
            why = head.reason(s, row, choices, value)
        return f"head {head.name!r}: index {value} {why}"

    def step(self, act: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every row by one action (checked first: an error changes nothing).

        :param act: from :meth:`as_actions`
        :return: ``rewards (B,)`` float64, ``terminated (B,)``, ``truncated (B,)`` and ``fail (B,)``,
            the cycle position of the first invalid head of each row (``-1``: the action was valid)
        :raises ValueError: in ``invalid_action="raise"`` mode, for the first row with an invalid action
        """
        cfg = self.config
        ok, fail = self.check(act)
        invalid = ~ok
        if cfg.invalid_action == "raise" and invalid.any():
            row = int(np.flatnonzero(invalid)[0])
            message = self.describe(row, act, int(fail[row]))
            raise ValueError(message if self.num == 1 else f"env {row}: {message}")
        rewards = np.zeros(self.num)
        terminated = np.zeros(self.num, dtype=bool)
        rows = self._rows if ok.all() else np.flatnonzero(ok)
        if rows.size:
            if self.joint:
                r, done = self._step_joint(rows, act[rows])
            else:
                r, done = self._step_sequential(rows, act[rows])
            rewards[rows] = r
            terminated[rows] = done
        if invalid.any():
            rewards[invalid] = -cfg.invalid_penalty
        s = self.state
        s.t += 1
        if cfg.max_steps is None:
            truncated = np.zeros(self.num, dtype=bool)
        else:
            truncated = (s.t >= cfg.max_steps) & ~terminated
        return rewards, terminated, truncated, fail

    def _apply(self, h: int, rows: np.ndarray, choices: dict[str, np.ndarray]) -> None:
        self.heads[h].apply(self.state, rows, choices)

    def _step_joint(self, rows: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        choices = {name: act[:, h] for h, name in enumerate(self.names)}
        for h in range(len(self.heads)):
            self._apply(h, rows, choices)
        return self.commit(rows, act)

    def _step_sequential(self, rows: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.state
        rewards = np.zeros(rows.size)
        done = np.zeros(rows.size, dtype=bool)
        pos = s.pos[rows]
        for h in self.free:
            sel = np.flatnonzero(pos == h) if len(self.free) > 1 else np.arange(rows.size)
            if not sel.size:
                continue
            r = rows[sel]
            s.pending[r, h] = act[sel]
            nxt = self._next_free[h]
            for j in range(h, nxt):
                if j in self.fixed:
                    s.pending[r, j] = self.fixed[j]
                self._apply(j, r, self._choices(r, j + 1))
            if nxt == len(self.heads):
                rewards[sel], done[sel] = self.commit(r, s.pending[r])
                s.pos[r] = self.free[0]
                s.pending[r] = -1
            else:
                s.pos[r] = nxt
        return rewards, done

    def commit(self, rows: np.ndarray, decisions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Finish the pending visit of ``rows``: pay the leg and the coverage, move to the exit.

        :param rows: ``(R,)`` rows whose cycle is complete
        :param decisions: ``(R, H)`` the cycle's choices
        :return: ``rewards (R,)`` and ``done (R,)`` (the mission's last area, closing leg included)
        """
        s = self.state
        # the whole batch (the common case): plain slices instead of gathers and scatters
        sel = slice(None) if rows.size == self.num else rows
        a = s.visit_area[sel]
        entry = s.visit_entry[sel]
        exit_ = s.visit_exit[sel].copy()
        st = s.step[sel].copy()
        leg = _norm2(entry - s.current[sel])
        if not st.all():
            leg[st == 0] = 0.0  # the first area: no incoming leg until the tour closes
        rewards = -(leg + s.visit_cover[sel])
        first = st == 0
        if first.any():
            s.first_entry[rows[first]] = entry[first]
            s.first_area[rows[first]] = a[first]
        s.visited[rows, a] = True
        s.current[sel] = exit_
        s.last_area[sel] = a
        s.decisions[rows, st] = decisions
        s.step[sel] = st + 1
        for h, union in self._union.items():
            self._counts[h][sel] -= union[rows, a]
        done = st + 1 == s.n[sel]
        if done.any():
            closing = _norm2(s.first_entry[sel] - exit_)
            rewards = np.where(done, rewards - closing, rewards)
        return rewards, done

    # ================================================================== finished episodes
    def mission(self, row: int) -> Mission:
        """The mission loaded in ``row`` (the given object, or one built from the generated corners)."""
        s = self.state
        given = s.missions[row]
        if given is not None:
            return given
        return Mission(s.corners[row, : s.n[row]], sweep_width=float(s.widths[row]), validate=False)

    def _missions(self, rows: np.ndarray, sizes: list[int]) -> list[Mission]:
        """The missions of ``rows``: the given objects, or ones made from the generated corners.

        Generated corners were valid when drawn and their centers are already computed (with
        ``polygon_centers``' additions, so equal bit for bit), so these missions are assembled
        directly on read-only views of one copy of the rows: a ``Mission(corners, validate=False)``
        per episode would cost several times more (``tests/test_env_vec.py`` checks that the two are
        indistinguishable).
        """
        s = self.state
        given = s.missions[rows]
        corners = s.corners[rows]  # fresh copies (fancy indexing); nothing else refers to them
        centers = s.centers[rows]
        corners.setflags(write=False)
        centers.setflags(write=False)
        new = object.__new__
        out = []
        for i, (g, k, w) in enumerate(zip(given.tolist(), sizes, s.widths[rows].tolist())):
            if g is None:
                g = new(Mission)
                g._corners = corners[i, :k]
                g.sweep_width = w
                g._centers = centers[i, :k]
            out.append(g)
        return out

    def finished(self, rows: np.ndarray) -> list[tuple[Plan, Mission]]:
        """Plans of the complete missions in ``rows``, costs recomputed from the geometry.

        Costs follow :func:`envs.make_plan` (legs exit -> next entry, closing leg last; coverage the
        sum of the chosen modes' lengths), computed for all rows at once.

        :return: one ``(Plan, Mission)`` per row
        """
        s = self.state
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return []
        n = s.n[rows]
        big_n = self.config.max_areas
        t = np.arange(big_n)
        real = t < n[:, None]
        dec = s.decisions[rows]
        order, corner, pattern = (
            np.where(real, dec[..., self.names.index(k)], 0) for k in ("area", "start", "pattern")
        )
        r = rows[:, None]
        entry = s.entry_points[r, order, corner]
        exit_ = s.exit_points[r, order, corner, pattern]
        nxt = np.where(t + 1 < n[:, None], t + 1, 0)
        legs = _norm2(np.take_along_axis(entry, nxt[..., None], axis=1) - exit_)
        transit = np.where(real, legs, 0.0).sum(axis=1)
        coverage = np.where(real, s.lengths[r, order, corner, pattern], 0.0).sum(axis=1)
        cost = transit + coverage if self.config.cost_model == "mission" else transit
        fields = np.stack([order, corner, pattern])  # (3, E, N), read-only views per plan
        fields.setflags(write=False)
        model = self.config.cost_model
        sizes = n.tolist()
        if all(k == big_n for k in sizes):
            orders, corners, patterns = fields[0], fields[1], fields[2]
        else:
            orders = [row[:k] for row, k in zip(fields[0], sizes)]
            corners = [row[:k] for row, k in zip(fields[1], sizes)]
            patterns = [row[:k] for row, k in zip(fields[2], sizes)]
        missions = self._missions(rows, sizes)
        out = []
        for o, c, z, total, tr, cov, m in zip(
            orders, corners, patterns, cost.tolist(), transit.tolist(), coverage.tolist(), missions
        ):
            out.append((Plan(o, c, z, total, tr, cov, model), m))
        return out
