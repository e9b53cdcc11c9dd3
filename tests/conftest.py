"""Shared test settings."""

from __future__ import annotations

import pytest
import torch as th


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Every test runs torch on one thread: the CI machine has 2 shared cores, where more threads
    only slow small models down."""
    n = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n)


class _FakeProgressBar:
    """Stands in for ``tqdm`` in SB3's progress-bar callback; records its total and its count."""

    def __init__(self, total: int, bars: list[_FakeProgressBar]) -> None:
        self.total, self.n = total, 0
        bars.append(self)

    def update(self, n: int) -> None:
        self.n += n

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass


@pytest.fixture
def progress_bars(monkeypatch: pytest.MonkeyPatch) -> list[_FakeProgressBar]:
    """Replace the ``tqdm`` of SB3's progress-bar callback; the bars it makes are appended to the
    returned list."""
    import stable_baselines3.common.callbacks as sb3_callbacks

    bars: list[_FakeProgressBar] = []
    monkeypatch.setattr(sb3_callbacks, "tqdm", lambda total: _FakeProgressBar(total, bars))
    return bars
