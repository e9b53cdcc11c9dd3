"""Actions of a batch: parsing, validity against the heads' masks, and the message of an invalid one.

Shapes: ``B`` missions, ``H`` heads in the cycle.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from envs.heads import Head
from envs.state import BatchState


class HeadBatch(Protocol):
    """What the action checks read of a batch (:class:`envs.batch.CoverageBatch` is one): its
    size, its cycle of heads and their kinds, its state and the choices made so far."""

    num: int
    heads: Sequence[Head]
    names: tuple[str, ...]
    sizes: np.ndarray
    fixed: dict[int, int]
    free: list[int]
    joint: bool
    state: BatchState

    @property
    def all_rows(self) -> np.ndarray: ...

    def rows_at(self, h: int) -> np.ndarray: ...

    def choices(self, rows: np.ndarray, upto: int) -> dict[str, np.ndarray]: ...


def as_actions(batch: HeadBatch, actions: np.ndarray) -> np.ndarray:
    """Check and convert actions: ``(B, H)`` (joint) or ``(B,)`` (sequential) int64.

    :raises ValueError: for a wrong shape or non-integer values
    """
    a = np.asarray(actions)
    shape = (batch.num, len(batch.heads)) if batch.joint else (batch.num,)
    if a.shape != shape:
        if a.shape == (*shape, 1):  # e.g. a Discrete action predicted as shape (1,)
            a = a[..., 0]
        else:
            what = f"({len(batch.heads)},) [" + ", ".join(batch.names) + "]" if batch.joint else "a scalar"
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


def check_actions(batch: HeadBatch, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which rows' actions are valid.

    :param act: from :func:`as_actions`
    :return: ``ok (B,)`` bool and ``fail (B,)``, the cycle position of the first invalid head
        (``-1``: valid)
    """
    s = batch.state
    ok = np.ones(batch.num, dtype=bool)
    fail = np.full(batch.num, -1, dtype=np.int64)
    if batch.joint:
        choices: dict[str, np.ndarray] = {}
        for h, head in enumerate(batch.heads):
            v = act[:, h]
            good = (v >= 0) & (v < batch.sizes[h])
            vc = np.where(good, v, 0)
            choices[head.name] = vc
            good &= head.allowed(s, batch.all_rows, choices, vc)
            fail[ok & ~good] = h
            ok &= good
        return ok, fail
    for h in batch.free:
        rows = batch.rows_at(h)
        if not rows.size:
            continue
        v = act[rows]
        good = (v >= 0) & (v < batch.sizes[h])
        vc = np.where(good, v, 0)
        choices = batch.choices(rows, h)
        choices[batch.names[h]] = vc
        good &= batch.heads[h].allowed(s, rows, choices, vc)
        ok[rows] = good
        fail[rows[~good]] = h
    return ok, fail


def describe_action(batch: HeadBatch, row: int, act: np.ndarray, h: int) -> str:
    """Error message for head ``h`` of ``row``: ``"head 'area': index 7 is already visited"``."""
    s = batch.state
    head = batch.heads[h]
    if batch.joint:
        choices = {batch.names[j]: int(act[row, j]) for j in range(h)}
        value = int(act[row, h])
    else:
        choices = {batch.names[j]: int(s.pending[row, j]) for j in range(h)}
        value = int(act[row])
    if not 0 <= value < batch.sizes[h]:
        why = f"is out of range [0, {batch.sizes[h]})"
    elif h in batch.fixed:
        why = f"is masked (head {head.name!r} is fixed to {batch.fixed[h]})"
    else:
        why = head.reason(s, row, choices, value)
    return f"head {head.name!r}: index {value} {why}"
