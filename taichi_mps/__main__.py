import sys

from taichi_mps.apps.cli import main

sys.exit(main())
