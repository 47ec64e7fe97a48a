"""The one exit-code rule of every softarm command and node.

- 0: done.
- 2 (``EXIT_ERROR``): a ``SoftarmError``, something the user can fix (a bad
  argument, file, configuration or bag), reported as the one line
  ``<prog>: error: <message>`` on stderr, never a traceback.
- 130 (``EXIT_INTERRUPTED``): stopped by Ctrl-C before finishing.

Argparse's own usage errors exit 2 as well. A command's ``main`` is wrapped with
``@command_main("prog")``; nodes get the same from ``softarm_common.ros.run_node``.
No rclpy here.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import ParamSpec

from softarm_common.errors import SoftarmError

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130

_P = ParamSpec("_P")


def report_error(prog: str, error: BaseException) -> int:
    """Print ``<prog>: error: <error>`` on stderr and return ``EXIT_ERROR``."""
    print(f"{prog}: error: {error}", file=sys.stderr, flush=True)
    return EXIT_ERROR


def command_main(prog: str) -> Callable[[Callable[_P, int]], Callable[_P, int]]:
    """Decorate a command's ``main`` with the exit-code rule (see the module).

    A ``BrokenPipeError`` (the reader of the output went away, as ``| head`` does)
    ends the command quietly with 0.
    """

    def decorate(main: Callable[_P, int]) -> Callable[_P, int]:
        @functools.wraps(main)
        def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> int:
            try:
                return main(*args, **kwargs)
            except SoftarmError as error:
                return report_error(prog, error)
            except KeyboardInterrupt:
                return EXIT_INTERRUPTED
            except BrokenPipeError:
                return 0

        return wrapper

    return decorate
