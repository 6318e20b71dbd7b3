"""``python -m puj.cli``: the ``puj`` command line."""

import sys

from . import main

sys.exit(main())
