"""``python -m g2g`` (and ``torchrun -m g2g``) is the ``g2g`` command."""

import sys

from g2g.cli import main

sys.exit(main())
