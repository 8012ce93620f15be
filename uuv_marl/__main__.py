import sys

from uuv_marl.cli import main

sys.exit(main())
