"""Old names of :class:`~rf_sb3.policy.RouteFormerPolicy` keywords, translated to the current ones.

``n_heads`` (Network I's attention heads) read like the env's *decision* heads (``area``,
``start``, ``pattern``), so the keyword is ``n_attention_heads`` now. The old name keeps working:

* given by a user (``RouteFormerPolicy(..., n_heads=4)``, ``REINFORCE(policy_kwargs={"n_heads": 4})``)
  it is translated with a ``DeprecationWarning``;
* read back from something saved before the rename (a model zip, a training checkpoint, a
  weights-only zip, an rl-zoo YAML config) it is translated **silently**: loaders call
  :func:`translate_policy_kwargs` with ``warn=False`` or build the policy inside
  :func:`saved_policy_kwargs`. The weights do not depend on the name, so they load unchanged.
"""

from __future__ import annotations

import contextlib
import contextvars
import warnings
from collections.abc import Iterator, Mapping
from typing import Any

#: old policy keyword → current keyword
RENAMED_POLICY_KWARGS: dict[str, str] = {"n_heads": "n_attention_heads"}

_SILENT: contextvars.ContextVar[bool] = contextvars.ContextVar("rf_sb3_saved_policy_kwargs", default=False)


@contextlib.contextmanager
def saved_policy_kwargs() -> Iterator[None]:
    """Within this block, policies built with an old keyword (from a saved model) do not warn."""
    token = _SILENT.set(True)
    try:
        yield
    finally:
        _SILENT.reset(token)


def warn_renamed(old: str, stacklevel: int = 3) -> None:
    """The ``DeprecationWarning`` for the old keyword ``old`` (nothing inside :func:`saved_policy_kwargs`)."""
    if _SILENT.get():
        return
    warnings.warn(
        f"RouteFormerPolicy keyword {old!r} is deprecated; use {RENAMED_POLICY_KWARGS[old]!r} "
        "(the attention heads of Network I, not the decision heads)",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def translate_policy_kwargs(
    kwargs: Mapping[str, Any] | None, warn: bool = False, stacklevel: int = 3
) -> dict[str, Any]:
    """``kwargs`` with every old keyword renamed (a new dict; ``None`` gives ``{}``).

    :param kwargs: policy keyword arguments, e.g. an algorithm's ``policy_kwargs``
    :param warn: issue a ``DeprecationWarning`` per old keyword (a user's call, not a saved model)
    :param stacklevel: the warning's stack level (callers pass theirs + 1)
    :raises ValueError: when an old keyword and its new name are both given with different values
    """
    out = dict(kwargs or {})
    for old, new in RENAMED_POLICY_KWARGS.items():
        if old not in out:
            continue
        value = out.pop(old)
        if new in out and out[new] != value:
            raise ValueError(
                f"policy_kwargs gives both {old!r}={value!r} (its old name) and {new!r}={out[new]!r}; "
                f"give {new!r} only"
            )
        out[new] = value
        if warn:
            warn_renamed(old, stacklevel=stacklevel + 1)
    return out
