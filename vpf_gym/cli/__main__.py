"""``python -m vpf_gym.cli``: the ``vpf-gym`` command."""

import sys

from vpf_gym.cli import main

sys.exit(main())
