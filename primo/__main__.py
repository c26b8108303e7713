import sys

from primo.cli import main

sys.exit(main())
