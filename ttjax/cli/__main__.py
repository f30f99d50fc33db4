import sys

from ttjax.cli import main

sys.exit(main())
