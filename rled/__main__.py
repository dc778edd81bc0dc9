"""``python -m rled``: the ``rled`` command."""

import sys

from rled.studies.cli import main

sys.exit(main())
