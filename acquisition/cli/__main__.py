"""``python -m acquisition.cli``: the ``gonio`` command."""

import sys

from acquisition.cli import main

sys.exit(main())
