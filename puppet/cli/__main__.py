"""``python -m puppet.cli``: the ``facepuppet`` command."""

import sys

from puppet.cli.main import main

sys.exit(main())
