#!/usr/bin/env python
"""Benchmark the reachability stages (trajectory PZs, PZ FK) against the numpy reference.

    python benchmarks/bench_reach.py --device cpu [--json out/bench.json] [--nmono 16,32]

The same code and options as ``waitr bench`` (waitr_warp.bench); see benchmarks/README.md.
"""

import sys

from waitr_warp.bench import main

if __name__ == "__main__":
    sys.exit(main())
