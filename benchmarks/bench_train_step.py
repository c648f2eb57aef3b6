"""Training throughput, fp32 against bf16 autocast, in one process: ``python benchmarks/bench_train_step.py
[--preset compact] [--steps 10]``; prints JSON (``hybrid_tio.learned.train_speed``). Report it with ``uptime``."""
from __future__ import annotations

import argparse
import json

from hybrid_tio.learned.presets import preset
from hybrid_tio.learned.train_speed import train_step_rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="compact", choices=["compact", "paper"])
    ap.add_argument("--batch-cuts", type=int, default=4)
    ap.add_argument("--cut-length", type=int, default=8)
    ap.add_argument("--steps", type=int, default=10)
    a = ap.parse_args()
    print(json.dumps(train_step_rates(preset(a.preset), a.batch_cuts, a.cut_length, a.steps)))


if __name__ == "__main__":
    main()
