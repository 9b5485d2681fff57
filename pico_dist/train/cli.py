"""``train.py`` / ``accelerate launch train.py --config configs/paper.yaml data.root=/data/SurgRIPE``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Train PICO (one process, or many under `accelerate launch`).",
        epilog="Overrides are dotted keys: data.root=/data/SurgRIPE data.tool=MBF loss.preset=rt+seg train.epochs=3",
    )
    parser.add_argument("--config", required=True, help="YAML config (configs/paper.yaml, demo.yaml, smoke.yaml)")
    parser.add_argument("overrides", nargs="*", help="section.key=value")
    args = parser.parse_args(argv)

    from pico_dist.train.config import ConfigError, load_config
    from pico_dist.train.loop import train
    from pico_dist.train.tracking import TrackingUnavailable

    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    try:
        train(cfg)
    except TrackingUnavailable as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    return 0
