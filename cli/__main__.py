import sys

from enslsr.cli import main

sys.exit(main())
