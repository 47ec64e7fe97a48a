"""Message type support without the interface code generator: 3 to 6 MB less per node.

Every message type loads its C type support through
``rosidl_generator_py.import_type_support``, the first time a node publishes,
subscribes or serves it. The package's ``__init__`` also imports its code generator
(``generate_py``), which a running node never calls, and with it lark, empy,
rosidl_pycommon and OpenSSL (through hashlib): 7.8 MiB resident in a bare node process,
3 to 6 MB in ours, some of which load OpenSSL anyway (docs/results/benchmarks.md, node
set). Upstream already tolerates the generator failing to import at run time;
``without_interface_generator`` makes it lazy instead: ``import_type_support`` is there
at once, ``generate_py`` on first use, so nothing that uses the package sees a
difference but the memory.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable
from types import ModuleType

PACKAGE = "rosidl_generator_py"


def without_interface_generator() -> bool:
    """Import ``rosidl_generator_py`` with its code generator deferred to first use.

    Call before the first node is created. Returns False, changing nothing, when the
    package is already imported or is not installed (an import of type support then
    fails as it would have).
    """
    if PACKAGE in sys.modules:
        return False
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or spec.submodule_search_locations is None:
        return False
    package = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = package
    try:
        support = importlib.import_module(f"{PACKAGE}.import_type_support_impl")
    except BaseException:
        del sys.modules[PACKAGE]
        raise
    package.import_type_support = support.import_type_support
    package.__all__ = ["import_type_support", "generate_py"]
    package.__getattr__ = _generator_on_first_use(package)
    return True


def _generator_on_first_use(package: ModuleType) -> Callable[[str], object]:
    """The package's PEP 562 ``__getattr__``: ``generate_py`` imported when first asked for."""

    def lookup(name: str) -> object:
        if name != "generate_py":
            raise AttributeError(f"module {PACKAGE!r} has no attribute {name!r}")
        generate_py = importlib.import_module(f"{PACKAGE}.generate_py_impl").generate_py
        package.generate_py = generate_py
        return generate_py

    return lookup
