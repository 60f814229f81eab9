import sys

from augv.app.cli import main

sys.exit(main())
