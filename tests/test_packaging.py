"""A regular (wheel) install carries everything the commands need, default configs included.

The wheel is built from a copy of the packaged folders, installed with ``pip --target`` into a
temporary folder, and its own ``rf-sb3`` script is run from outside the source tree, so nothing of
the checkout (nor the editable install) can stand in for a file the wheel lacks.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from _env_helpers import TINY_TUNE_ARGV, TINY_TUNE_OVERRIDES, TINY_TUNE_PARAMS

from rf_sb3.cli import main
from rf_sb3.train_config import DEFAULT_CONFIGS, default_config_path, load_config

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("rf_sb3", "envs", "tuning", "zoo_configs")
TINY = TINY_TUNE_PARAMS


def _run(cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kwargs)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg, ignore=ignore)
    out = tmp_path_factory.mktemp("dist")
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            ".",
        ],
        cwd=src,
    )
    (whl,) = out.glob("rf_sb3-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("site")
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ]
    )
    return site


def test_wheel_holds_the_packages_and_the_default_configs(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for pkg in PACKAGES:
        assert f"{pkg}/__init__.py" in names, pkg
    shipped = {p.name for p in DEFAULT_CONFIGS.glob("*.yml")}
    assert shipped >= {"reinforce.yml", "ppo_mask.yml"}
    for yml in shipped:
        assert f"zoo_configs/{yml}" in names
    assert "rf_sb3/py.typed" in names
    assert not any(n.startswith("tests/") for n in names)
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "rf-sb3 = rf_sb3.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def _wheel_command(site: Path, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site), "OMP_NUM_THREADS": "1"}
    code = "import rf_sb3, sys; from rf_sb3.cli import main; print('FROM', rf_sb3.__file__); sys.exit(main(sys.argv[1:]))"
    return _run([sys.executable, "-c", code, *args], cwd=cwd, env=env)


def test_train_and_tune_without_conf_from_the_installed_wheel(installed, tmp_path):
    script = installed / "bin" / "rf-sb3"
    assert script.is_file()  # the console script is installed with the wheel
    work = tmp_path / "elsewhere"
    work.mkdir()
    train = _wheel_command(
        installed,
        [
            "train",
            "--algo",
            "reinforce",
            "--params",
            *TINY,
            "epoch_size:16",
            "--env-kwargs",
            "n_areas:5",
            "-n",
            "100",
            "--out",
            str(work / "m.zip"),
            "-v",
            "0",
        ],
        cwd=work,
    )
    assert f"FROM {installed}" in train.stdout  # the wheel's code ran, not the checkout's
    assert (work / "m.zip").is_file()
    tune = _wheel_command(
        installed,
        [
            *TINY_TUNE_ARGV,
            "--reference",
            "none",
            *TINY_TUNE_OVERRIDES,
            "--study-name",
            "s",
            "--out",
            str(work / "tune"),
            "-v",
            "0",
        ],
        cwd=work,
    )
    assert f"FROM {installed}" in tune.stdout
    assert (work / "tune" / "s.yml").is_file()


def test_missing_or_unreadable_config_names_the_file_and_the_algorithm(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"no default config for algorithm 'dqn'.*dqn\.yml"):
        default_config_path("dqn")
    missing = tmp_path / "nope.yml"
    assert (
        main(["train", "--algo", "reinforce", "--conf", str(missing), "--out", str(tmp_path / "m.zip")]) == 2
    )
    err = capsys.readouterr().err
    assert str(missing) in err and "'reinforce'" in err
    bad = tmp_path / "bad.yml"
    bad.write_text("RouteFormer/CoverageRouting-v0: [unclosed\n")
    with pytest.raises(ValueError, match=r"bad\.yml \(algorithm 'ppo_mask'\) cannot be read"):
        load_config(bad, algo="ppo_mask")
    assert main(["tune", "--algo", "reinforce", "--conf", str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "'reinforce'" in err
    assert not (tmp_path / "m.zip").exists() and not (tmp_path / "o").exists()
