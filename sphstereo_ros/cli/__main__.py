"""``python -m sphstereo_ros.cli`` is the ``sphstereo`` command."""
from . import console_main

console_main()
