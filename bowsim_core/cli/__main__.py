"""``python -m bowsim_core.cli``: the ``bowsim`` command."""

import sys

from bowsim_core.cli import main

sys.exit(main())
