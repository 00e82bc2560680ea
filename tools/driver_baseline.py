"""The baseline of `scripts/bench_acquire`: the bare driver reading a rig's stream for DURATION
seconds of device time, in its own process. Prints `rows cpu_s wall_s gaps` on one line.
`python -m tools.driver_baseline URL DURATION`."""
from __future__ import annotations

import argparse
import time

from drivers import open_rig

from .args import positive_float


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.driver_baseline", description=__doc__)
    ap.add_argument("url", help="the rig's port or URL")
    ap.add_argument("duration", type=positive_float, help="seconds of device time to read")
    args = ap.parse_args(argv)
    rows = 0
    with open_rig(args.url) as rig:
        rig.identify()
        rig.set_disc_rates((100.0, 100.0, 100.0))
        rig.start_stream()
        c0, t0, first = time.process_time(), time.monotonic(), None
        for b in rig.batches():
            first = b.t_s[0] if first is None else first
            rows += len(b)
            if b.t_s[-1] - first >= args.duration:
                break
        cpu, wall = time.process_time() - c0, time.monotonic() - t0
        rig.stop_stream()
    print(rows, cpu, wall, rig.stats.gaps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
