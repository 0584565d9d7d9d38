"""Whether `make setup` has to build one of compat_interfaces/ into the venv.

    python tools/compat_interfaces.py PACKAGE VENV

Prints one line saying which, and exits 0 when an installed PACKAGE is used as it is, 3 when the
compatible package is to be built and installed into VENV: PACKAGE is not importable, or the
importable one is our own copy installed in VENV (its share/PACKAGE/package.xml is inside VENV and
carries the marker), which is rebuilt whenever its sources change.
"""
from __future__ import annotations

import importlib
import os
import pathlib
import sys

MARKER = "<terrain_deform_compat_interfaces/>"
USE, BUILD = 0, 3


def package_xml(package: str, module_file: str | None) -> pathlib.Path | None:
    """share/PACKAGE/package.xml of the prefix the module came from (or of a prefix on the path)."""
    candidates: list[pathlib.Path] = []
    if module_file:
        candidates += pathlib.Path(module_file).resolve().parents
    prefixes = os.environ.get("HOST_AMENT_PREFIX_PATH", "") + os.pathsep + \
        os.environ.get("AMENT_PREFIX_PATH", "")
    candidates += [pathlib.Path(p) for p in prefixes.split(os.pathsep) if p]
    for prefix in candidates:
        xml = prefix / "share" / package / "package.xml"
        if xml.is_file():
            return xml
    return None


def decide(package: str, venv: str) -> tuple[int, str]:
    try:
        module = importlib.import_module(f"{package}.msg")
    except ImportError:
        return BUILD, f"{package}: building the compatible interface package (none installed)"
    module_file = getattr(module, "__file__", None)
    xml = package_xml(package, module_file)
    if xml is None:
        return USE, f"{package}: using the installed package at {module_file or package}"
    ours = xml.resolve().is_relative_to(pathlib.Path(venv).resolve()) and MARKER in xml.read_text()
    if ours:
        return BUILD, f"{package}: building the compatible interface package (replacing the copy built earlier)"
    return USE, f"{package}: using the installed package at {xml.parent}"


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    status, line = decide(argv[1], argv[2])
    print(line)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv))
