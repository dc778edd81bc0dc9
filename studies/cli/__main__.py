"""``python -m rled.studies.cli``: the ``rled`` command."""

import sys

from . import main

sys.exit(main())
