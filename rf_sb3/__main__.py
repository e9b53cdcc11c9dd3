import sys

from rf_sb3.cli import main

sys.exit(main())
