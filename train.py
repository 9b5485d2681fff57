"""Entry point: ``accelerate launch train.py --config configs/paper.yaml data.root=/data/SurgRIPE``."""

import sys

from pico_dist.train.cli import main

if __name__ == "__main__":
    sys.exit(main())
