"""The learned planner's memory bound: the estimate's scaling, the refusal above the limit, errors."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from _fake_backend import FakeBackend

from envs import make_missions
from rf_sb3.planner import Planner
from rf_sb3.planner_memory import (
    BASE,
    DECODER_BYTES_PER_AREA,
    DEFAULT_LIMIT_MB,
    PlannerMemoryError,
    check_planner_memory,
    memory_limit_bytes,
    planner_memory_bytes,
)


def _model(knn: int | None = None, embed_dim: int = 128) -> SimpleNamespace:
    encoder = SimpleNamespace(embed_dim=embed_dim, knn=knn, chunk_elems=1 << 21)
    return SimpleNamespace(policy=SimpleNamespace(encoder=encoder))


def test_dense_estimate_is_quadratic_and_knn_linear() -> None:
    def enc(n: int, knn: int | None) -> int:  # the encoder part alone
        return planner_memory_bytes(n, 1, 128, knn) - BASE - DECODER_BYTES_PER_AREA * n

    assert enc(400, None) / enc(200, None) == pytest.approx(4.0, rel=0.05)
    assert enc(400, 16) / enc(200, 16) == pytest.approx(2.0, rel=0.05)
    assert enc(200, 16) < enc(200, None) / 5
    # without gradients the encoder takes one large mission at a time: B only scales the decoder
    one, eight = planner_memory_bytes(200, 1), planner_memory_bytes(200, 8)
    assert eight - one == 7 * DECODER_BYTES_PER_AREA * 200


def test_200_areas_fit_the_default_limit_with_symmetries() -> None:
    need = check_planner_memory(_model(), [200] * 8)
    assert 0 < need < DEFAULT_LIMIT_MB * 2**20


def test_planner_refuses_above_the_limit_before_decoding(monkeypatch) -> None:
    backend = FakeBackend(200)
    backend.model = _model()
    planner = Planner(backend=backend)
    mission = make_missions("paper", 150, 1, seed=1)[0]
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", "50")
    with pytest.raises(PlannerMemoryError, match=r"limit of 50 MiB.*RF_SB3_PLANNER_MEMORY_MB"):
        planner.plan(mission, decode="symmetry")
    assert backend.calls == []  # nothing ran
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", "4096")
    plan = planner.plan(mission, decode="symmetry")
    assert sorted(plan.order.tolist()) == list(range(150))


def test_bad_limit_is_named(monkeypatch) -> None:
    for bad in ("lots", "0", "-5"):
        monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", bad)
        with pytest.raises(ValueError, match="RF_SB3_PLANNER_MEMORY_MB"):
            memory_limit_bytes()


def test_corner_edge_features_add_their_tensor() -> None:
    """``edge_features="corners"`` keeps a ``(B, N, N, 17)`` feature tensor beside the edge tensors."""
    from rf_sb3.planner_memory import ENCODER_EDGE_TENSORS
    from rf_sb3.policy.encoder import GatedGCNEncoder

    center, corners = (planner_memory_bytes(200, 1, 128, None, n_edge_features=f) for f in (1, 17))
    assert (corners - BASE) / (center - BASE) == pytest.approx(
        1 + 16 / (ENCODER_EDGE_TENSORS * 128), rel=0.01
    )
    encoder = GatedGCNEncoder(4, embed_dim=16, n_layers=1, edge_features="corners")
    model = SimpleNamespace(policy=SimpleNamespace(encoder=encoder))
    assert check_planner_memory(model, [50]) == planner_memory_bytes(50, 1, 16, None, n_edge_features=17)


def test_the_check_counts_one_backend_batch_not_the_whole_request(monkeypatch) -> None:
    """A backend that decodes in batches (``batch_size``) peaks at one batch: a long request that
    fits batch by batch is planned; without ``batch_size`` the whole request counts."""
    missions = make_missions("paper", 20, 40, seed=2)  # x 8 symmetries = 320 rollouts
    one_batch = planner_memory_bytes(20, 32)
    whole = planner_memory_bytes(20, 320)
    assert one_batch < whole
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", str((one_batch + whole) / 2 / 2**20))
    unbatched = FakeBackend(20, model=_model())
    with pytest.raises(PlannerMemoryError, match="planning 320 rollout"):
        Planner(backend=unbatched).plan(missions, decode="symmetry")
    assert unbatched.calls == []
    batched = FakeBackend(20, model=_model(), batch_size=32)
    plans = Planner(backend=batched).plan(missions, decode="symmetry")
    assert len(plans) == 40 and batched.calls == [
        (320, True)
    ]  # the planner hands over all; the backend batches
    batched.batch_size = 320
    with pytest.raises(PlannerMemoryError, match="planning 320 rollout"):
        Planner(backend=batched).plan(missions, decode="symmetry")
