"""``python -m gravcomp`` runs the ``gravcomp`` command."""

import sys

from gravcomp.cli import main

sys.exit(main())
