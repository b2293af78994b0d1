"""``python -m vpf_gym.cli``: the ``vpf-gym`` command."""

import sys

from vpf_gym.cli import main

if __name__ == "__main__":  # not on import (the API reference imports every module)
    sys.exit(main())
