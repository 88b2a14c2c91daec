"""``python -m lccfw`` is the ``lccfw`` command."""

import sys

try:
    from lccfw.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line is still being imported
    print("Interrupted.", file=sys.stderr)
    sys.exit(130)

main()
