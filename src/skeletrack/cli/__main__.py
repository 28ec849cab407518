"""``python -m skeletrack.cli`` runs the command line, as ``python -m skeletrack`` does."""

import sys

from . import main

sys.exit(main())
