"""The bundle's entry point: the same `handteach` command."""

import multiprocessing
import sys

from handteach.cli import main

if __name__ == "__main__":
    multiprocessing.freeze_support()
    sys.exit(main())
