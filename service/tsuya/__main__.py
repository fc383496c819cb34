"""`python -m tsuya`: the `tsuya` command."""

import sys

from .cli import main

sys.exit(main())
