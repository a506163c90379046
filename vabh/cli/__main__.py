"""``python -m vabh.cli``: the ``vabh`` command."""

import sys

from vabh.cli import main

sys.exit(main())
