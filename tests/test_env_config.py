"""One source of env options (``EnvConfig``, one validator per field), heads by position, and an
``envs`` package whose modules import on their own (no import cycle)."""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
from _env_helpers import DirectionHead

from envs import CoverageRoutingAEC, CoverageRoutingEnv, CoverageRoutingVecEnv
from envs.config import OPTION_NAMES, EnvConfig
from envs.heads import HEADS, head_position, register_head

ROOT = Path(__file__).resolve().parents[1]


def test_every_option_has_one_validator() -> None:
    validators = {name.removeprefix("_valid_") for name in vars(EnvConfig) if name.startswith("_valid_")}
    assert validators == set(OPTION_NAMES) == {f.name for f in fields(EnvConfig) if f.init}


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"n_areas": 0}, "n_areas must be a positive integer, got 0"),
        ({"n_areas": 4, "max_areas": 3}, r"max_areas must be an integer >= n_areas \(4\), got 3"),
        ({"regime": "moon"}, "unknown regime 'moon'; choose one of"),
        ({"action_mode": "both"}, r"unknown action_mode 'both'; choose one of \['joint', 'sequential'\]"),
        ({"invalid_action": "ignore"}, "invalid_action must be one of"),
        ({"sweep_width": 0.0}, "sweep_width must be a positive finite number, got 0.0"),
        ({"invalid_penalty": -1.0}, "invalid_penalty must be a finite number >= 0, got -1.0"),
        ({"cost_model": "fuel"}, "unknown cost_model 'fuel'"),
        ({"heads": ("area", "pattern", "start")}, "must come in that order"),
        ({"fixed_heads": {"area": 1}}, "head 'area' \\(the first of the cycle\\) cannot be fixed"),
        ({"fixed_heads": {"pattern": 3}}, r"fixed_heads\['pattern'\] must be an index in \[0, 3\), got 3"),
        (
            {"cost_model": "tsp", "fixed_heads": {"start": 2}},
            r"cost_model 'tsp' \(areas as points\) fixes head 'start' to 0",
        ),
        ({"max_steps": 0}, "max_steps must be a positive integer or None, got 0"),
    ],
)
def test_each_field_is_validated_by_name(options: dict, message: str) -> None:
    for make in (
        EnvConfig,
        lambda **kw: CoverageRoutingVecEnv(2, **kw),
        lambda **kw: CoverageRoutingEnv(**kw),
    ):
        with pytest.raises(ValueError, match=message):
            make(**options)


def test_defaults_and_derived_values() -> None:
    cfg = EnvConfig()
    assert (cfg.n_areas, cfg.max_areas, cfg.cost_model, cfg.action_mode, cfg.max_steps) == (
        20,
        20,
        "transit",
        "joint",
        None,
    )
    tsp = EnvConfig(n_areas=5, cost_model="tsp", invalid_action="penalize", action_mode="sequential")
    assert tsp.cost_model == "tsp" and tsp.fixed_heads == {"start": 0, "pattern": 0}
    assert tsp.max_steps == 4 * 5 * 1  # one free head: area
    assert EnvConfig(**tsp.kwargs()) == tsp


def test_the_envs_read_one_config() -> None:
    options = {
        "n_areas": 4,
        "max_areas": 6,
        "action_mode": "sequential",
        "cost_model": "mission",
        "fixed_heads": {"start": 1},
    }
    want = EnvConfig(**options)
    assert CoverageRoutingEnv(**options).config == want
    assert CoverageRoutingVecEnv(3, seed=0, **options).config == want
    assert CoverageRoutingAEC(**options).env.config == want
    with pytest.raises(TypeError, match="unknown env option 'n_area'; the options are"):
        CoverageRoutingVecEnv(2, n_area=4)
    with pytest.raises(TypeError, match="unknown env option 'colour'"):
        CoverageRoutingEnv(colour="red")


@pytest.fixture
def direction_head():
    register_head(DirectionHead)
    yield
    HEADS.pop("direction")


def test_a_mid_cycle_head_is_rejected_by_name(direction_head) -> None:
    with pytest.raises(ValueError, match=r"head 'direction' at cycle position 2: the cycle must begin with"):
        CoverageRoutingEnv(n_areas=3, heads=("area", "start", "direction", "pattern"))
    with pytest.raises(ValueError, match=r"head 'direction' at cycle position 1"):
        EnvConfig(heads=("area", "direction", "start", "pattern"))
    env = CoverageRoutingEnv(n_areas=3, heads=("area", "start", "pattern", "direction"))  # appended: fine
    assert env.action_space.nvec.tolist() == [3, 4, 3, 2]


def test_head_positions(direction_head) -> None:
    assert [head_position(h) for h in ("area", "start", "pattern")] == [0, 1, 2]
    assert head_position("direction", ("area", "start", "pattern", "direction")) == 3
    with pytest.raises(
        ValueError, match=r"head 'direction' is not in the cycle \['area', 'start', 'pattern'\]"
    ):
        head_position("direction")


_IMPORT_EACH = """
import importlib, sys
for name in sys.argv[1:]:
    for key in [k for k in sys.modules if k == "envs" or k.startswith("envs.")]:
        del sys.modules[key]  # every envs module imported again from scratch, as in a new interpreter
    importlib.import_module("envs." + name)
"""


def test_every_envs_module_imports_alone() -> None:
    """Each ``envs`` module imports first, with no ``envs`` module loaded before it (one interpreter
    for all, third-party packages kept loaded: a fresh interpreter per module costs 1-2 s each)."""
    modules = sorted(p.stem for p in (ROOT / "envs").glob("*.py") if p.stem != "__init__")
    assert {"batch", "state", "episodes", "actions", "costs", "config", "heads", "plan"} <= set(modules)
    run = subprocess.run(
        [sys.executable, "-c", _IMPORT_EACH, *modules], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert run.returncode == 0, f"importing the envs modules one by one failed:\n{run.stderr}"


def _runtime_imports(path: Path) -> set[str]:
    """The ``envs`` modules a module imports when it is imported (``TYPE_CHECKING`` blocks left out)."""
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:  # module level only: imports inside functions are lazy
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("envs."):
            out.add(node.module.removeprefix("envs."))
        elif isinstance(node, ast.Import):
            out |= {a.name.removeprefix("envs.") for a in node.names if a.name.startswith("envs.")}
    return out


def test_envs_has_no_import_cycle() -> None:
    graph = {p.stem: _runtime_imports(p) for p in (ROOT / "envs").glob("*.py") if p.stem != "__init__"}
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        assert name not in path, f"import cycle: {' -> '.join((*path, name))}"
        if name not in done:
            for dep in graph.get(name, ()):
                visit(dep, (*path, name))
            done.add(name)

    for name in graph:
        visit(name, ())
    assert (
        graph["heads"] == set() and "batch" not in graph["config"]
    )  # the cycle batch -> config -> heads -> batch


def test_the_removed_option_names_fail_clearly() -> None:
    """``tsp_mode`` (now ``cost_model="tsp"``) and ``mode`` (now ``action_mode``) are unknown options."""
    for old in ({"tsp_mode": True}, {"mode": "sequential"}):
        for make in (
            EnvConfig.make,
            lambda **kw: CoverageRoutingEnv(**kw),
            lambda **kw: CoverageRoutingVecEnv(2, **kw),
            lambda **kw: CoverageRoutingAEC(**kw),
        ):
            with pytest.raises(TypeError, match=f"unknown env option {next(iter(old))!r}; the options are"):
                make(n_areas=3, **old)
    assert not hasattr(EnvConfig(), "mode") and not hasattr(EnvConfig(), "tsp_mode")
    assert not hasattr(CoverageRoutingEnv(n_areas=3), "mode")
