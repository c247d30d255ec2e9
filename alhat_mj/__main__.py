"""``python -m alhat_mj``: the ``alhat`` command."""

import sys

from .cli import main

sys.exit(main())
