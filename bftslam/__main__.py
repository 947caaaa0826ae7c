"""``python -m bftslam``."""

import sys

from bftslam.cli import main

sys.exit(main())
