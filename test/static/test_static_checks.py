"""Static checks, as ROS 2 Python packages run ament_flake8 and mypy: lint (ruff) and types (mypy)."""
import pathlib
import shutil
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def _tool(name):
    path = shutil.which(name, path=str(pathlib.Path(sys.executable).parent))
    if path is None:
        pytest.skip(f"{name} is not installed here (make setup installs it)")
    return path


def test_lint_passes():
    result = subprocess.run([_tool("ruff"), "check", "terrain_deform", "test", "tools"], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_types_check():
    result = subprocess.run([_tool("mypy"), "terrain_deform"], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
