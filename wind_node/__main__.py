"""``python3 -m wind_node`` is the ``windcomp`` command."""

import sys

from wind_node.cli import main

sys.exit(main())
