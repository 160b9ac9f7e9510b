"""``python -m aloha_gpa.cli``: the ``aloha-gpa`` command (e.g. under ``torchrun``)."""

import sys

from aloha_gpa.cli import main

sys.exit(main())
