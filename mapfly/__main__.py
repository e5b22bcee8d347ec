"""`python -m mapfly` runs the command line."""

import sys

from mapfly.cli import main

sys.exit(main())
