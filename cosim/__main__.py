"""``python -m cosim`` runs the ``swreg`` command line."""

import sys

from .cli import main

sys.exit(main())
