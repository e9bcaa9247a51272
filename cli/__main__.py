"""``python -m cli`` runs the ``gravcomp`` command."""

import sys

from cli import main

sys.exit(main())
