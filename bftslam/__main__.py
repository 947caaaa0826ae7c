"""``python -m bftslam``."""

import os
import sys

from bftslam.cli import main
from bftslam.swarm_signals import PARENT_ENV, die_with_parent

die_with_parent(os.environ.get(PARENT_ENV))  # a child of ``bftslam swarm`` dies with it
sys.exit(main())
