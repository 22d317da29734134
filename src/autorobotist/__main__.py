"""``python -m autorobotist``: the command line."""

import sys

from autorobotist.cli.main import main

sys.exit(main())
