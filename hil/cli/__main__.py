"""``python -m hil.cli`` (how nodes are launched): the ``fourwics`` command line."""

import sys

from hil.cli import main

sys.exit(main())
