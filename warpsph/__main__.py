"""`python -m warpsph` runs the command line (entry.py installs the start-up signal handlers first)."""
import sys

from .entry import main

sys.exit(main())
