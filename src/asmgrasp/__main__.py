import sys

from asmgrasp.cli import main

sys.exit(main())
