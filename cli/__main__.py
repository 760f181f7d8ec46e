"""``python -m fluxprobe.cli`` runs the command line."""

import sys

from fluxprobe.cli.main import main

sys.exit(main())
