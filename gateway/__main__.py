"""``python -m gateway`` works like the ``quadvote`` command."""

import sys

from gateway.cli import main

sys.exit(main())
