"""``python -m plumetrace``: the command line (plumetrace.cli)."""

import sys

from plumetrace.cli import main

sys.exit(main())
