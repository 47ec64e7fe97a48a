"""Point the ROS wheels' CMake exports at this venv's Python.

The ROS 2 Jazzy wheels on PyPI were built where Python lived at
/opt/python/cp311-cp311; their exported ``*__rosidl_generator_pyExport.cmake``
files name that Python's include directory and numpy's, and CMake refuses to
generate an interface package until they name ours. Safe to run again: a file
that already names our paths is left untouched.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

FOREIGN_PREFIX = "/opt/python/cp311-cp311"


def replacements() -> dict[str, str]:
    """Foreign paths, longest first, mapped to this interpreter's."""
    numpy_include = numpy.get_include()
    site_packages = str(Path(numpy.__file__).resolve().parents[1])
    return {
        f"{FOREIGN_PREFIX}/lib/python3.11/site-packages/numpy/_core/include": numpy_include,
        f"{FOREIGN_PREFIX}/lib/python3.11/site-packages": site_packages,
        f"{FOREIGN_PREFIX}/include/python3.11": sysconfig.get_paths()["include"],
    }


def fix(prefix: Path) -> int:
    """Rewrite every CMake file under ``prefix/share``; return how many changed."""
    mapping = replacements()
    changed = 0
    for path in sorted((prefix / "share").glob("*/cmake/*.cmake")):
        text = path.read_text()
        if FOREIGN_PREFIX not in text:
            continue
        for old, new in mapping.items():
            text = text.replace(old, new)
        path.write_text(text)
        changed += 1
    return changed


def main() -> int:
    """Fix the exports of the running venv and say how many files changed."""
    prefix = Path(sys.prefix)
    changed = fix(prefix)
    left = [
        str(p)
        for p in (prefix / "share").glob("*/cmake/*.cmake")
        if FOREIGN_PREFIX in p.read_text()
    ]
    if left:
        print(f"fix_ros_exports: foreign paths remain in {left}", file=sys.stderr)
        return 1
    print(f"fix_ros_exports: {changed} CMake export file(s) rewritten under {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
