"""``python -m cosim`` runs the ``swreg`` command line."""

import sys

try:
    from cosim.cli import main
except KeyboardInterrupt:  # Ctrl-C while starting up
    print("swreg: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
