"""``python -m rimppl.cli`` (also what torchrun runs: ``torchrun -m rimppl.cli train ...``)."""

import sys

from rimppl.cli.app import main

sys.exit(main())
