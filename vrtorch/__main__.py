"""``python -m vrtorch`` is the ``vrtorch`` command."""
import sys

from vrtorch.cli import main

sys.exit(main())
