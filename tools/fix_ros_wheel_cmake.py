"""Point the ROS wheels' exported CMake targets at this interpreter's headers.

The PyPI wheels of ROS 2 were built in a manylinux container, and the CMake
export files they install name that container's include directories
(/opt/python/cpXY-cpXY/...). CMake refuses imported targets whose include
directories do not exist, so building any interface package against the wheels
fails. This rewrites those paths, inside the given prefix only, to the running
interpreter's include directory and numpy's. It is idempotent.
"""
import pathlib
import re
import sys
import sysconfig

import numpy

FOREIGN_PYTHON = re.compile(r"/opt/python/cp\d+-cp\d+/include/python\d+\.\d+")
FOREIGN_NUMPY = re.compile(r"/opt/python/cp\d+-cp\d+/lib/python\d+\.\d+/site-packages/numpy/_core/include")


def fix_prefix(prefix: pathlib.Path) -> int:
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    changed = 0
    for path in (prefix / "share").glob("*/cmake/*.cmake"):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        fixed = FOREIGN_NUMPY.sub(numpy_include, text)
        fixed = FOREIGN_PYTHON.sub(python_include, fixed)
        if fixed != text:
            path.write_text(fixed)
            changed += 1
    return changed


if __name__ == "__main__":
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix)
    print(f"fixed {fix_prefix(root)} CMake export files under {root}")
