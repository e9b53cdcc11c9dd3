"""Batched dynamics of the coverage-routing env: ``B`` missions stepped by one set of numpy calls.

:class:`CoverageBatch` is the only implementation of the env's dynamics. The single Gymnasium env
is a batch of one, the VecEnv a batch of ``num_envs``, the PettingZoo view a batch of one in
sequential mode, so their dynamics are identical by construction. There is no Python loop over
missions anywhere except where Python objects per finished episode are wanted (the ``Plan`` and
``Mission`` of :meth:`CoverageBatch.finished`, in :mod:`envs.episodes`). The arrays live in
:class:`envs.state.BatchState`; action parsing is :mod:`envs.actions`.

Shapes: ``B`` missions, ``N = max_areas``, ``K`` corners, ``P`` patterns, ``H`` heads in the cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs.actions import as_actions, check_actions, describe_action
from envs.config import EnvConfig, table_shape
from envs.costs import PENALTY_KEY, norm2, remember_modes
from envs.episodes import finished_plans, row_mission
from envs.generators import make_corners
from envs.heads import head_position
from envs.mission import Mission
from envs.plan import Plan
from envs.solved import solve_rows
from envs.state import BatchState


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
        self.fixed = {head_position(k, self.names): v for k, v in config.fixed_heads.items()}
        # solved heads act as heads fixed to 0 during the episode; the mode DP decides them at its end
        self.solved = [head_position(k, self.names) for k in config.solved_heads]
        self.fixed.update({h: 0 for h in self.solved})
        #: solved head -> its mask table before the placeholder restriction (what the DP may choose)
        self.solved_tables: dict[str, np.ndarray] = {}
        self.free = [h for h in range(len(self.heads)) if h not in self.fixed]
        # next free cycle position after each position (len(heads): the cycle is complete)
        self._next_free = [
            next((j for j in self.free if j > h), len(self.heads)) for h in range(len(self.heads))
        ]
        self.joint = config.action_mode == "joint"
        self.state = BatchState(
            self.num, self.names, config.max_areas, config.n_corners, config.cost_model, config.sweep_width
        )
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
        drawn = corners.shape[2]  # the generators' quadrilaterals
        counts = None
        if drawn < cfg.n_corners:  # more corner slots: the padding repeats each area's last corner
            corners = np.concatenate(
                [corners, np.repeat(corners[:, :, -1:], cfg.n_corners - drawn, axis=2)], axis=2
            )
            counts = np.full((rows.size, cfg.max_areas), drawn, dtype=np.int64)
        elif drawn > cfg.n_corners:
            raise ValueError(f"regime {cfg.regime!r} draws {drawn}-corner areas; n_corners={cfg.n_corners}")
        if cfg.n_areas < cfg.max_areas:
            pad = np.zeros((rows.size, cfg.max_areas, cfg.n_corners, 2))
            pad[:, : cfg.n_areas] = corners
            corners = pad
        self.load(
            rows, corners, np.full(rows.size, cfg.n_areas), np.full(rows.size, cfg.sweep_width), None, counts
        )

    def check_missions(self, missions: Sequence[Mission]) -> None:
        """Check that given missions fit this env.

        Areas with fewer corners than the env's ``n_corners`` are padded (their extra corner slots
        are masked); an area with more does not fit.

        :raises ValueError: naming the mission that does not fit (not a Mission, too many corners or areas)
        """
        cfg = self.config
        for i, m in enumerate(missions):
            if not isinstance(m, Mission):
                raise ValueError(f"mission {i}: expected an envs.Mission, got {type(m).__name__}")
            if m.n_corners > cfg.n_corners:
                big = int(np.argmax(m.corner_counts))
                raise ValueError(
                    f"mission {i}: has K={m.n_corners} corners per area (area {big}); this env takes at "
                    f"most n_corners={cfg.n_corners} (EnvConfig n_corners)"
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
        counts = None
        for i, m in enumerate(missions):
            if m.padded or m.n_corners != cfg.n_corners:
                if counts is None:
                    counts = np.full((rows.size, cfg.max_areas), cfg.n_corners, dtype=np.int64)
                counts[i, : m.n_areas] = m.corner_counts
                m = m.with_corners(cfg.n_corners)
            corners[i, : m.n_areas] = m.corners
        n = np.array([m.n_areas for m in missions], dtype=np.int64)
        widths = np.array([m.sweep_width for m in missions], dtype=np.float64)
        given = np.empty(rows.size, dtype=object)
        given[:] = list(missions)
        self.load(rows, corners, n, widths, given, counts)
        if not self.state.cost_model.points:  # the geometry just computed serves plan_cost too
            s = self.state
            for row, m in zip(rows.tolist(), missions):
                k = m.n_corners  # the env's extra slots are copies of the last corner's values
                remember_modes(m, s.exit_points[row, : m.n_areas, :k], s.lengths[row, : m.n_areas, :k])

    def load(
        self,
        rows: np.ndarray,
        corners: np.ndarray,
        n: np.ndarray,
        widths: np.ndarray,
        missions: np.ndarray | None,
        counts: np.ndarray | None = None,
    ) -> None:
        """Reset ``rows`` to the start of new missions.

        :param rows: ``(R,)`` batch rows
        :param corners: ``(R, N, K, 2)`` valid corners, zeros beyond each mission's ``n``
        :param n: ``(R,)`` real areas per mission
        :param widths: ``(R,)`` sweep widths
        :param missions: ``(R,)`` object array of the given Mission objects, or ``None`` (generated)
        :param counts: ``(R, N)`` corners of each area (slots beyond repeat its last corner), or
            ``None`` (every area has ``K``)
        """
        whole = rows.size == self.num and np.array_equal(rows, self._rows)
        sel = slice(None) if whole else rows  # plain copies instead of scatters for the whole batch
        area_mask = self.state.load_geometry(sel, corners, n, widths, missions, whole, counts)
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
            if h in self.solved:
                if head.name not in self.solved_tables:
                    self.solved_tables[head.name] = np.zeros((self.num, *shape[1:]), dtype=bool)
                self.solved_tables[head.name][sel] = table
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
        if s.penalty is not None:
            out[PENALTY_KEY] = s.penalty[sel].astype(np.float32)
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
    @property
    def all_rows(self) -> np.ndarray:
        """``(B,)`` every row index."""
        return self._rows

    def rows_at(self, h: int) -> np.ndarray:
        """Rows whose head to decide is at cycle position ``h`` (sequential mode)."""
        return self._rows if len(self.free) == 1 else np.flatnonzero(self.state.pos == h)

    def choices(self, rows: np.ndarray, upto: int) -> dict[str, np.ndarray]:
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
            rows = self.rows_at(h)
            if rows.size:
                out[rows, : self.sizes[h]] = self.heads[h].mask(s, rows, self.choices(rows, h))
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
        """:func:`envs.actions.as_actions`: ``(B, H)`` (joint) or ``(B,)`` (sequential) int64."""
        return as_actions(self, actions)

    def check(self, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`envs.actions.check_actions`: ``ok (B,)`` and ``fail (B,)`` (first invalid head, ``-1``)."""
        return check_actions(self, act)

    def describe(self, row: int, act: np.ndarray, h: int) -> str:
        """:func:`envs.actions.describe_action`: ``"head 'area': index 7 is already visited"``."""
        return describe_action(self, row, act, h)

    # ================================================================== dynamics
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
                self._apply(j, r, self.choices(r, j + 1))
            if nxt == len(self.heads):
                rewards[sel], done[sel] = self.commit(r, s.pending[r])
                s.pos[r] = self.free[0]
                s.pending[r] = -1
            else:
                s.pos[r] = nxt
        return rewards, done

    def commit(self, rows: np.ndarray, decisions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Finish the pending visit of ``rows``: pay the leg and the mode cost, move to the exit.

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
        leg = norm2(entry - s.current[sel])
        if not st.all():
            leg[st == 0] = 0.0  # the first area: no incoming leg until the tour closes
        rewards = -(leg + s.visit_mode_cost[sel])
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
        if self.solved:  # nothing is paid until the mode DP has priced the whole order
            rewards = np.zeros(rows.size)
            if done.any():
                rewards[done] = -self.solve_modes(rows[done])
            return rewards, done
        if done.any():
            closing = norm2(s.first_entry[sel] - exit_)
            rewards = np.where(done, rewards - closing, rewards)
        return rewards, done

    def solve_modes(self, rows: np.ndarray) -> np.ndarray:
        """:func:`envs.solved.solve_rows`: decide the solved heads of the complete ``rows``; their plans' costs."""
        return solve_rows(self.state, self.names, self.solved, self.solved_tables, rows)

    # ================================================================== finished episodes
    def mission(self, row: int) -> Mission:
        """The mission loaded in ``row`` (the given object, or one built from the generated corners)."""
        return row_mission(self.state, row)

    def finished(self, rows: np.ndarray) -> list[tuple[Plan, Mission]]:
        """:func:`envs.episodes.finished_plans`: one ``(Plan, Mission)`` per complete row of ``rows``."""
        return finished_plans(self.state, rows)
