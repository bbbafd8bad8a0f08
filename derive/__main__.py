"""Command line: python -m derive --N 6 --out generated."""

import sys

from .write import main

sys.exit(main())
