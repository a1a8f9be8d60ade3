import sys

from ddtrack.hil.cli.main import main

sys.exit(main())
