"""``python -m pmform``: the same as the ``pmform`` command."""

import sys

from .cli import main

sys.exit(main())
