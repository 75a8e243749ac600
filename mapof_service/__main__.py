"""``python -m mapof_service`` runs the CLI."""

import sys

from mapof_service.cli import main

sys.exit(main())
