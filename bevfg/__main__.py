import sys

from bevfg.cli import main

sys.exit(main())
