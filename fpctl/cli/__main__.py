"""``python -m fpctl.cli``: the same as the ``fpctl`` command."""

import sys

from fpctl.cli import main

sys.exit(main())
