"""``python -m qpik.cli``."""

import sys

from . import main

sys.exit(main())
