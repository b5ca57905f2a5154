"""``python -m service.cli`` runs ``haulwise``."""

import sys

from service.cli import main

sys.exit(main())
