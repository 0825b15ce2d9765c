"""``python -m rbcdd.cli``: the ``rbcdd`` command."""

import sys

from rbcdd.cli import main

sys.exit(main())
