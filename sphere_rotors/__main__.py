"""``python -m sphere_rotors``: the command line."""

import sys

from sphere_rotors.cli import main

if __name__ == "__main__":
    sys.exit(main())
