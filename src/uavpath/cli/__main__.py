"""``python -m uavpath.cli ...``: the ``uavpath`` command."""

import sys

from uavpath.cli import main

sys.exit(main())
