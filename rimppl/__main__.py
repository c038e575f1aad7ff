"""``python -m rimppl``: the command line."""

import sys

from rimppl.cli.app import main

sys.exit(main())
