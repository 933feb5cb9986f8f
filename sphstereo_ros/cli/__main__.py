"""``python -m sphstereo_ros.cli`` is the ``sphstereo`` command."""
import sys

from . import main

sys.exit(main())
