import sys

from augv.cli import main

sys.exit(main())
