"""``python -m rcbht_monitor.cli``: the ``rcbht`` command."""

import sys

from rcbht_monitor.cli import main

sys.exit(main())
