import sys

from pico_dist.cli import main

sys.exit(main())
