"""``python -m softarm_tools.cli``: the same as the ``softarm`` command."""

import sys

from softarm_tools.cli import main

sys.exit(main())
