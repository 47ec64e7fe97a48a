"""``python -m softarm_driver.cli``: the same as the ``softarm`` command."""

import sys

from softarm_driver.cli import main

sys.exit(main())
