"""The README's colcon workflow: both packages build into an install space and run from it."""
import glob
import os
import shutil
import signal
import subprocess
import sys

import pytest

from terrain_deform.testing.process import read_until

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VENV_BIN = os.path.dirname(sys.executable)
PREFIX = os.path.dirname(VENV_BIN)


def _share_the_kernel_cache(install):
    """Give the installed package the source tree's compiled kernels, so that the run pays for one
    warm-up, not two of the same code. numba keys a cache entry on its source file's modification
    time and size, which the install keeps: an entry serves only the source it was compiled from,
    and a kernel whose source changed since is compiled again where it is installed."""
    source = os.path.join(REPO, "terrain_deform")
    installed = [os.path.dirname(init) for init in glob.glob(
        str(install / "terrain_deform" / "**" / "terrain_deform" / "__init__.py"), recursive=True)]
    assert len(installed) == 1, installed  # site-packages, or dist-packages on Debian's Python
    for cached in glob.glob(os.path.join(source, "**", "__pycache__", "*.nb[ic]"), recursive=True):
        target = os.path.join(installed[0], os.path.relpath(cached, source))
        if os.path.isdir(os.path.dirname(os.path.dirname(target))):
            os.makedirs(os.path.dirname(target), exist_ok=True)
            shutil.copy2(cached, target)


@pytest.mark.timeout(420)
def test_colcon_builds_both_packages_and_the_installed_node_starts(tmp_path):
    colcon = os.path.join(VENV_BIN, "colcon")
    if not os.path.exists(colcon) or shutil.which("cmake") is None:
        pytest.skip("colcon or cmake missing (run make setup)")
    env = dict(os.environ, AMENT_PREFIX_PATH=PREFIX, CMAKE_PREFIX_PATH=PREFIX,
               PATH=VENV_BIN + os.pathsep + os.environ.get("PATH", ""))
    # colcon does not descend into a directory that is itself a package: name both.
    build = subprocess.run(
        [colcon, "build", "--base-paths", REPO, os.path.join(REPO, "msg_defs"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install"),
         "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=280)
    assert build.returncode == 0, build.stdout + build.stderr
    assert "2 packages finished" in build.stdout
    _share_the_kernel_cache(tmp_path / "install")

    script = f"""
set -e
source {tmp_path}/install/setup.bash
python -c 'import terrain_deform_msgs as m, terrain_deform as t; print(m.__file__); print(t.__file__)'
exec {tmp_path}/install/terrain_deform/lib/terrain_deform/terrain_node --ros-args -p grid.size_x:=32 -p grid.size_y:=32
"""
    proc = subprocess.Popen(["bash", "-c", script], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines = read_until(proc, "terrain 32 x 32")
        output = "".join(lines)
        assert "terrain 32 x 32" in output, output
        assert f"{tmp_path}/install/terrain_deform_msgs" in lines[0], output
        assert f"{tmp_path}/install/terrain_deform" in lines[1], output
        os.killpg(proc.pid, signal.SIGINT)
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0
