"""``python -m pmform`` is the ``pmform`` command."""

import sys

from .cli import main

sys.exit(main())
