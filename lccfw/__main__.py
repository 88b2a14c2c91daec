"""``python -m lccfw`` is the ``lccfw`` command."""

from lccfw.cli import main

main()
