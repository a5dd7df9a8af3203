"""``python -m mkrobot``: the same as the ``mkrobot`` console script."""
import sys

from mkrobot.cli import main

sys.exit(main())
