"""A model file is data, never code (issue 27): crafted, corrupt and fuzzed zips through every entry
point that loads a model, and the explicit trust a full SB3 checkpoint needs."""

from __future__ import annotations

import base64
import copy
import io
import json
import random
import time
import tracemalloc
import zipfile
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
import torch as th
from _env_helpers import save_tiny_maskable_ppo

import envs
from rf_sb3.models import file_format as ff
from rf_sb3.models.file_format import ModelFileError, UntrustedCheckpointError
from rf_sb3.models.registry import ModelInfo
from rf_sb3.planner import Planner

N = 5


class _Touch:
    """Unpickling this creates ``path``: the payload of a malicious ``:serialized:`` entry."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _payload(marker: Path) -> dict:
    return {
        ":type:": "<class 'gymnasium.spaces.dict.Dict'>",
        ":serialized:": base64.b64encode(cloudpickle.dumps(_Touch(marker))).decode(),
    }


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, payload in members.items():
            zf.writestr(name, payload)
    return path


def _with_data(src: Path, out: Path, change) -> Path:
    members = _members(src)
    data = json.loads(members["data"])
    change(data)
    members["data"] = json.dumps(data).encode()
    return _write(out, members)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    th.set_num_threads(1)
    return save_tiny_maskable_ppo(tmp_path_factory.mktemp("ckpt") / "ppo.zip", N, 8)


@pytest.fixture(scope="module")
def weights(checkpoint: Path, tmp_path_factory) -> Path:
    from rf_sb3.models.weights import export_checkpoint

    out = tmp_path_factory.mktemp("w") / "tiny.zip"
    return export_checkpoint(checkpoint, out, ModelInfo(name="tiny", n=N), trusted=True)


@pytest.fixture()
def marker(tmp_path: Path) -> Path:
    return tmp_path / "pwned"


@pytest.fixture()
def crafted(weights: Path, tmp_path: Path, marker: Path) -> Path:
    """The issue's attack: a weights-only zip whose observation_space is a pickled payload."""
    return _with_data(
        weights, tmp_path / "crafted.zip", lambda d: d.update(observation_space=_payload(marker))
    )


@pytest.fixture()
def crafted_checkpoint(checkpoint: Path, tmp_path: Path, marker: Path) -> Path:
    """A full SB3 checkpoint whose observation_space is the payload (SB3 would unpickle it)."""
    return _with_data(
        checkpoint, tmp_path / "crafted_ckpt.zip", lambda d: d.update(observation_space=_payload(marker))
    )


def test_the_payload_does_run_when_unpickled(crafted, marker) -> None:
    """The control: SB3's own loader runs it, so the tests below would catch a loader that does."""
    from stable_baselines3.common.save_util import load_from_zip_file

    assert not marker.exists()
    load_from_zip_file(crafted, device="cpu")
    assert marker.exists()


# --------------------------------------------------------------------------- every entry point
def test_load_weights_and_the_planner_refuse_the_crafted_zip(crafted, marker) -> None:
    from rf_sb3.models.loading import load_model
    from rf_sb3.models.weights import load_weights

    for load in (load_weights, load_model, Planner.load):
        with pytest.raises(ModelFileError, match=r"observation_space: a ':serialized:' \(pickled\) entry"):
            load(crafted)
    with pytest.raises(ModelFileError, match="':serialized:'"):
        Planner.load(crafted, trusted=True)  # a weights-only zip is never unpickled, trusted or not
    assert not marker.exists()


def test_cli_plan_demo_benchmark_and_model_check_refuse_it(crafted, marker, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    fields = Path(__file__).parent / "data" / "fields_zurich.geojson"
    data = tmp_path / "d.npz"
    envs.save_missions(data, envs.make_missions("paper", N, 2, seed=5))
    runs = [
        ["plan", str(fields), "--model", str(crafted), "--out", str(tmp_path / "x.plan")],
        [
            "plan",
            str(fields),
            "--model",
            str(crafted),
            "--trust-checkpoint",
            "--out",
            str(tmp_path / "x.plan"),
        ],
        ["demo", "--n", str(N), "--model", str(crafted), "--solvers", "nearest"],
        [
            "benchmark",
            "--data",
            str(data),
            "--methods",
            f"routeformer:model={crafted}",
            "--no-progress",
            "--out",
            str(tmp_path / "r"),
        ],
        ["model", "check", str(crafted)],
        ["model", "export", str(crafted), str(tmp_path / "out.zip"), "--trust-checkpoint"],
    ]
    for argv in runs:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "':serialized:'" in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not marker.exists() and not (tmp_path / "x.plan").exists() and not (tmp_path / "out.zip").exists()


def test_init_from_refuses_the_crafted_weights_zip(crafted, marker) -> None:
    from rf_sb3 import REINFORCE

    env = envs.CoverageRoutingVecEnv(4, n_areas=N, max_areas=8, seed=0)
    kwargs = {"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8}
    with pytest.raises(ValueError, match=r"init_from: .*':serialized:'"):
        REINFORCE("RouteFormerPolicy", env, policy_kwargs=kwargs, device="cpu", init_from=crafted)
    assert not marker.exists()


def test_init_from_a_crafted_checkpoint_reads_its_tensors_only(
    checkpoint, crafted_checkpoint, marker
) -> None:
    """A checkpoint's pickled ``data`` is never read by init_from: no trust needed, nothing runs."""
    from rf_sb3 import REINFORCE
    from rf_sb3.models.file_format import read_policy_tensors

    env = envs.CoverageRoutingVecEnv(4, n_areas=N, max_areas=8, seed=0)
    kwargs = {"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8}
    model = REINFORCE(
        "RouteFormerPolicy", env, policy_kwargs=kwargs, device="cpu", init_from=crafted_checkpoint
    )
    source = read_policy_tensors(checkpoint)
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, source[key]), key
    assert not marker.exists()


def test_a_checkpoint_needs_explicit_trust_everywhere(crafted_checkpoint, marker, tmp_path, capsys) -> None:
    from rf_sb3.cli import main
    from rf_sb3.models.checkpoints import detect_algo
    from rf_sb3.models.loading import load_model
    from rf_sb3.models.registry import read_info
    from rf_sb3.models.weights import export_checkpoint

    assert detect_algo(crafted_checkpoint) == "maskable_ppo"  # told from the JSON's key names
    assert read_info(crafted_checkpoint) is None
    for load in (load_model, Planner.load):
        with pytest.raises(UntrustedCheckpointError, match=r"unpickles.*trusted=True.*rf-sb3 model export"):
            load(crafted_checkpoint)
    with pytest.raises(UntrustedCheckpointError):
        export_checkpoint(crafted_checkpoint, tmp_path / "w.zip")
    fields = Path(__file__).parent / "data" / "fields_zurich.geojson"
    for argv in (
        ["plan", str(fields), "--model", str(crafted_checkpoint), "--out", str(tmp_path / "x.plan")],
        ["model", "export", str(crafted_checkpoint), str(tmp_path / "w.zip")],
        ["demo", "--n", str(N), "--model", str(crafted_checkpoint), "--solvers", "nearest"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert (
            "--trust-checkpoint" in err
            and "rf-sb3 model export" in err
            and len(err.strip().splitlines()) == 1
        )
    assert not marker.exists() and not (tmp_path / "w.zip").exists() and not (tmp_path / "x.plan").exists()


def test_a_format_1_zip_needs_trust_and_re_exports_to_the_same_weights(weights, tmp_path, marker) -> None:
    """The old weights-only format (SB3-pickled spaces): refused untrusted, converted when trusted."""
    from stable_baselines3.common.save_util import save_to_zip_file

    from rf_sb3.cli import main
    from rf_sb3.models.weights import load_weights

    model = load_weights(weights)
    contents = ff.read_weights_zip(weights)
    data = {
        "observation_space": model.observation_space,
        "action_space": model.action_space,
        "policy_class": "RouteFormerPolicy",
        "policy_kwargs": contents.policy_kwargs,
        "rf_sb3_model": contents.info.to_dict(),
    }
    old = tmp_path / "old.zip"
    save_to_zip_file(old, data=data, params={"policy": contents.state})
    with pytest.raises(UntrustedCheckpointError, match="old format 1"):
        Planner.load(old)
    crafted_old = _with_data(
        old, tmp_path / "old_crafted.zip", lambda d: d.update(action_space=_payload(marker))
    )
    with pytest.raises(UntrustedCheckpointError):
        Planner.load(crafted_old)
    assert not marker.exists()
    assert main(["model", "export", str(old), str(tmp_path / "new.zip"), "--trust-checkpoint"]) == 0
    new = ff.read_weights_zip(tmp_path / "new.zip")
    assert new.info == contents.info and new.policy_kwargs == contents.policy_kwargs
    assert new.state.keys() == contents.state.keys()
    assert all(th.equal(new.state[k], contents.state[k]) for k in new.state)
    assert (tmp_path / "new.zip").read_bytes() == weights.read_bytes()  # deterministic bytes


def test_the_shipped_models_are_format_2() -> None:
    from rf_sb3.models.registry import MODELS_DIR, shipped_names

    for name in shipped_names():
        contents = ff.read_weights_zip(MODELS_DIR / f"{name}.zip")
        assert contents.info.name == name


# --------------------------------------------------------------------------- refused, one line each
def _set(path: list, value):
    def change(data: dict) -> None:
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _drop(path: list):
    def change(data: dict) -> None:
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return change


OBS = ["observation_space", "spaces"]
REFUSALS = [
    (_set(["extra"], 1), r"unknown \['extra'\]"),
    (_drop(["policy_kwargs"]), r"missing \['policy_kwargs'\]"),
    (_set([ff.FORMAT_KEY], 3), "reads weights-only format 2"),
    (_set([ff.FORMAT_KEY], True), "reads weights-only format 2"),
    (_set(["policy_class"], "os.system"), "policy_class 'os.system'"),
    (_set(["policy_kwargs", "embed_dim"], "16"), r"policy_kwargs.embed_dim: expected int, got str"),
    (_set(["policy_kwargs", "embed_dim"], True), r"policy_kwargs.embed_dim: expected int, got bool"),
    (_set(["policy_kwargs", "optimizer_class"], "torch.optim.Adam"), "unknown key 'optimizer_class'"),
    (_set(["policy_kwargs", "embed_dim"], 10**9), r"outside \[1, 8192\]"),
    (_set(["policy_kwargs"], {":serialized:": "AAAA"}), r"policy_kwargs: a ':serialized:' \(pickled\) entry"),
    (_set(["rf_sb3_model", "n"], "5"), r"rf_sb3_model.n: expected int, got str"),
    (_set(["rf_sb3_model", "surprise"], 1), "rf_sb3_model: unknown key 'surprise'"),
    (_set(["rf_sb3_model", "env_kwargs"], {"n_areas": 20}), r"\['n_areas'\] are not env options"),
    (_set(["rf_sb3_model", "source"], {"x": {":serialized:": "AAAA"}}), "':serialized:'"),
    (_set(["rf_sb3_model", "policy_kwargs"], {"embed_dim": 32}), "metadata's policy_kwargs differ"),
    (_set([*OBS, "surprise"], {"type": "MultiBinary", "shape": [3]}), "unknown observation key"),
    (_set([*OBS, "corners", "dtype"], "float64"), "expected 'float32'"),
    (_set([*OBS, "corners", "type"], "Graph"), "expected 'Box' or 'MultiBinary'"),
    (_set([*OBS, "corners", "shape"], [8, 0, 2]), r"shape\[1\]: expected an integer"),
    (_set([*OBS, "corners", "shape"], [8, -4, 2]), r"shape\[1\]: expected an integer"),
    (_set([*OBS, "corners", "shape"], [4096, 4096, 2]), "observation elements, more than"),
    (_set([*OBS, "corners", "low"], "nan"), "expected a float32 number"),
    (_set([*OBS, "corners", "high"], 1e300), "expected a float32 number"),
    (_set([*OBS, "corners", "low"], 2.0), "bounds .* are empty"),
    (_set([*OBS, "corners", "extra"], 1), r"unknown \['extra'\]"),
    (_set([*OBS, "corners", "shape"], [8, 5, 2]), "do not build a policy|do not fit"),
    (_set(["action_space", "nvec"], [8, 4]), "do not build a policy"),
    (_set(["action_space", "nvec"], [8, 4, "3"]), r"nvec\[2\]: expected an integer"),
    (_set(["action_space"], {"type": "Discrete", "n": 3}), r"keys \['n', 'type'\] expected"),
    (_set(["policy_kwargs", "embed_dim"], 32), "weights do not fit the policy its data describes"),
    (_set(["policy_kwargs", "n_layers"], 3), r"weights do not fit .*missing \['encoder.layers."),
]


@pytest.mark.parametrize("change, message", REFUSALS)
def test_a_malformed_data_json_is_refused_naming_the_problem(weights, tmp_path, change, message) -> None:
    from rf_sb3.models.weights import load_weights

    def both(data: dict) -> None:  # a change of policy_kwargs is made to the metadata's copy too
        before = copy.deepcopy(data["policy_kwargs"])
        change(data)
        if "policy_kwargs" in data and data["policy_kwargs"] != before:
            data["rf_sb3_model"]["policy_kwargs"] = copy.deepcopy(data["policy_kwargs"])

    bad = _with_data(weights, tmp_path / "bad.zip", both)
    with pytest.raises(ModelFileError, match=message) as info:
        load_weights(bad)
    assert "\n" not in str(info.value) and str(bad) in str(info.value)


def test_huge_policy_kwargs_are_refused_without_building_the_policy(weights, tmp_path) -> None:
    """22 G parameters described, 0 allocated: the shapes are compared on torch's meta device."""
    from rf_sb3.models.weights import load_weights

    def big(data: dict) -> None:
        data["policy_kwargs"].update(embed_dim=8192, n_layers=64)
        data["rf_sb3_model"]["policy_kwargs"] = copy.deepcopy(data["policy_kwargs"])

    bad = _with_data(weights, tmp_path / "big.zip", big)
    start = time.perf_counter()
    with pytest.raises(ModelFileError, match="weights do not fit"):
        load_weights(bad)
    assert time.perf_counter() - start < 30


def _tensors(state: dict) -> bytes:
    buf = io.BytesIO()
    th.save(state, buf)
    return buf.getvalue()


def test_bad_weights_members_are_refused(weights, tmp_path, marker) -> None:
    from rf_sb3.models.weights import load_weights

    members = _members(weights)
    state = ff.read_weights_zip(weights).state
    key = next(k for k, v in state.items() if v.dtype == th.float32)
    pickled = io.BytesIO()
    th.save({"x": _Touch(marker)}, pickled)  # torch.save pickles the object: weights_only refuses it
    cases = [
        ({**members, "policy.pth": pickled.getvalue()}, "not a tensors-only state dict"),
        ({**members, "policy.pth": _tensors({**state, key: state[key].double()})}, "dtype torch.float64"),
        ({**members, "policy.pth": _tensors({**state, key: state[key] * float("nan")})}, "NaN or infinite"),
        ({**members, "policy.pth": _tensors({**state, "../evil": th.zeros(1)})}, "not a module path"),
        ({**members, "policy.pth": _tensors({k: v for k, v in state.items() if k != key})}, "missing"),
        ({**members, "policy.pth": b"not a torch file"}, "not a tensors-only state dict"),
        ({"data": members["data"]}, r"expected exactly \['data', 'policy.pth'\]"),
        ({**members, "extra.pth": b""}, r"expected exactly \['data', 'policy.pth'\]"),
    ]
    for i, (zipped, message) in enumerate(cases):
        with pytest.raises(ModelFileError, match=message):
            load_weights(_write(tmp_path / f"bad{i}.zip", zipped))
    assert not marker.exists()


def test_corrupt_oversized_and_odd_files_are_refused(weights, tmp_path) -> None:
    from rf_sb3.models.weights import load_weights

    raw = weights.read_bytes()
    members = _members(weights)
    cases = {
        "empty.zip": (b"", "not a readable SB3 model zip"),
        "text.zip": (b"not a zip at all", "not a readable SB3 model zip"),
        "truncated.zip": (raw[: len(raw) // 2], "not a readable SB3 model zip|truncated or corrupt"),
        "tail.zip": (raw[len(raw) // 2 :], "not a readable SB3 model zip|truncated or corrupt"),
    }
    for name, (payload, message) in cases.items():
        (tmp_path / name).write_bytes(payload)
        with pytest.raises(ModelFileError, match=message):
            load_weights(tmp_path / name)
    # a data member that inflates past its limit is refused from its header, never inflated
    big = _write(tmp_path / "big.zip", {**members, "data": b" " * (ff.MAX_DATA_BYTES + 1)})
    assert big.stat().st_size < 100_000
    with pytest.raises(ModelFileError, match="over its 4 MiB limit"):
        load_weights(big)
    deep = _write(tmp_path / "deep.zip", {**members, "data": b"[" * 100_000 + b"]" * 100_000})
    with pytest.raises(ModelFileError, match=r"not JSON|nests deeper"):
        load_weights(deep)
    nan = _write(
        tmp_path / "nan.zip", {**members, "data": members["data"].replace(b'"low": 0.0', b'"low": NaN', 1)}
    )
    with pytest.raises(ModelFileError, match="non-standard JSON constant NaN"):
        load_weights(nan)
    listed = _write(tmp_path / "list.zip", {**members, "data": b"[1, 2]"})
    with pytest.raises(ModelFileError, match="not an object"):
        load_weights(listed)


# --------------------------------------------------------------------------- fuzzing
def _mutations(data: dict, rng: random.Random) -> dict:
    """``data`` with one random value replaced, deleted or added, anywhere in the tree."""
    data = copy.deepcopy(data)
    paths = []

    def walk(node, path):
        if isinstance(node, dict):
            for k, v in node.items():
                paths.append((*path, k))
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                paths.append((*path, i))
                walk(v, (*path, i))

    walk(data, ())
    path = rng.choice(paths)
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    values = [None, True, -1, 0, 1, 2**31, 1e308, -1e308, 0.5, "", "x", "inf", "-inf", [], {}, [1, 2, 3],
              [2**20] * 6, {"a": 1}, {":serialized:": "gASV"}, "RouteFormerPolicy", "float32", "Box"]  # fmt: skip
    op = rng.random()
    if op < 0.15 and isinstance(parent, dict):
        del parent[path[-1]]
    elif op < 0.25 and isinstance(parent, dict):
        parent[rng.choice(["x", "type", "shape", "name", "n_layers", ":type:"])] = rng.choice(values)
    else:
        parent[path[-1]] = rng.choice(values)
    return data


def test_fuzzed_files_raise_clear_errors_quickly_within_bounded_memory(weights, tmp_path) -> None:
    """Random bytes, random JSON mutations of a real file and random byte flips: each load either
    succeeds or raises :class:`ModelFileError` (one line), in well under a second, and the Python
    heap (numpy arrays of the spaces included) never grows past 64 MiB."""
    from rf_sb3.models.weights import load_weights

    rng = random.Random(27)
    members = _members(weights)
    data = json.loads(members["data"])
    raw = weights.read_bytes()
    files = []
    for i in range(20):
        files.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 4000))))
        if i % 4 == 0:  # random bytes behind a real zip's signature
            files[-1] = b"PK\x03\x04" + files[-1]
    for _ in range(150):
        mutated = json.dumps(_mutations(data, rng)).encode()
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("data", mutated)
            zf.writestr("policy.pth", members["policy.pth"])
        files.append(buf.getvalue())
    for _ in range(30):
        flipped = bytearray(raw)
        for _ in range(rng.randint(1, 8)):
            flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
        files.append(bytes(flipped))
    path = tmp_path / "fuzz.zip"
    outcomes = {"loaded": 0, "refused": 0}
    tracemalloc.start()
    try:
        for payload in files:
            path.write_bytes(payload)
            start = time.perf_counter()
            try:
                load_weights(path)
                outcomes["loaded"] += 1
            except ModelFileError as exc:
                assert "\n" not in str(exc)
                outcomes["refused"] += 1
            assert time.perf_counter() - start < 5
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20
    assert outcomes["refused"] > 100 and outcomes["loaded"] > 0  # harmless mutations (e.g. notes) load


def test_a_loaded_model_plans_like_its_checkpoint(checkpoint, weights) -> None:
    missions = envs.make_missions("paper", N, 3, seed=4)
    a = Planner.load(checkpoint, trusted=True).plan(missions)
    b = Planner.load(weights).plan(missions)
    assert [p.cost for p in a] == [p.cost for p in b]
    assert all(np.array_equal(p.order, q.order) for p, q in zip(a, b))


def test_model_export_and_check_commands(checkpoint, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    out = tmp_path / "mine.zip"
    argv = ["model", "export", str(checkpoint), str(out), "--trust-checkpoint", "--name", "mine"]
    assert main([*argv, "--env-kwargs", "[1]"]) == 2 and not out.exists()
    assert "--env-kwargs: expected a JSON object" in capsys.readouterr().err
    assert main(argv) == 0 and "weights-only model 'mine'" in capsys.readouterr().out
    contents = ff.read_weights_zip(out)
    assert contents.info.name == "mine" and contents.info.algo == "maskable_ppo"
    assert main(["model", "check", str(out)]) == 0
    assert '"name": "mine"' in capsys.readouterr().out
    assert main(["model", "check", str(checkpoint)]) == 2
    assert "full SB3 training checkpoint" in capsys.readouterr().err
