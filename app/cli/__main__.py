"""``python -m app.cli``: the ``iagf-sa`` command line."""

import sys

from app.cli.main import main

sys.exit(main())
