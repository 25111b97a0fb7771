#!/usr/bin/env python3
"""Times reading every message of a rosbag2 bag with the `rosbags` package (no CDR decoding),
for `bevheight bench bag`, which reads the same bag with the Rust reader in the same run.

Usage: bench_rosbags_read.py BAG [REPETITIONS]
Prints JSON: {"seconds": median, "all": [...], "messages": N, "bytes": B}.
Needs: pip install rosbags
"""

import json
import sys
import time
from pathlib import Path

from rosbags.rosbag2 import Reader


def read_once(bag: Path) -> tuple[float, int, int]:
    start = time.perf_counter()
    count = size = 0
    with Reader(bag) as reader:
        for _conn, _t, raw in reader.messages():
            count += 1
            size += len(raw)
    return time.perf_counter() - start, count, size


def main() -> int:
    bag = Path(sys.argv[1])
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    runs = [read_once(bag) for _ in range(max(1, reps))]
    times = sorted(r[0] for r in runs)
    print(json.dumps({'seconds': times[len(times) // 2], 'all': times,
                      'messages': runs[0][1], 'bytes': runs[0][2]}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
