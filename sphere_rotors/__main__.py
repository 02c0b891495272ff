"""``python -m sphere_rotors``: the command line."""

import sys

from sphere_rotors.cli import main

sys.exit(main())
