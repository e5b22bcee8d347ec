"""Flight metrics, plots and animations of runs and bundles (issue 7)."""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
