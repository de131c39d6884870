"""``python -m hausr_client``: the ``hausr-client`` command, where the script is not on PATH."""

import sys

from .cli import main

sys.exit(main())
