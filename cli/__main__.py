"""`python -m cli`: the `assist` command (how the supervisor starts each service)."""

import sys

from cli import main

sys.exit(main())
