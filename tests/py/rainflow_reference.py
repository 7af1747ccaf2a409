#!/usr/bin/env python3
"""Reference rainflow counts from the PyPI `rainflow` package (ASTM E1049-85).

Generates random series with Python's `random` module (no numpy), counts them with
`rainflow.extract_cycles` and prints one JSON object per line (JSON Lines):

    {"kind": ..., "series": [...], "cycles": [{"range", "mean", "count", "i_start", "i_end"}]}

Used by twin/tests/rainflow_python.rs to check `twin::rainflow::count_cycles` against the
package. Exit status 3 (with a message on stderr) means the `rainflow` module is missing.

Usage:
    python3 tests/py/rainflow_reference.py --seed 1 --count 50 [--min-len 2] [--max-len 500]
    python3 tests/py/rainflow_reference.py --series=-2,1,-3,5,-1,3,-4,4,-2
"""

import argparse
import json
import math
import random
import sys

EXIT_NO_MODULE = 3

# Series generators. The continuous ones have no ties (agreement is expected bit for bit up to
# float parsing); the integer one produces plateaus and equal ranges, which exercises the
# reversal and tie conventions.
KINDS = ("uniform", "walk", "sine_noise", "integers")


def make_series(rng, kind, n):
    if kind == "uniform":
        return [rng.uniform(-100.0, 100.0) for _ in range(n)]
    if kind == "walk":
        x, out = rng.uniform(-10.0, 10.0), []
        for _ in range(n):
            x += rng.gauss(0.0, 1.0)
            out.append(x)
        return out
    if kind == "sine_noise":
        period = rng.uniform(3.0, 50.0)
        amp = rng.uniform(0.1, 1.0e4)
        mean = rng.uniform(-1.0e4, 1.0e4)
        return [
            mean + amp * math.sin(2.0 * math.pi * k / period) + rng.gauss(0.0, 0.05 * amp)
            for k in range(n)
        ]
    if kind == "integers":
        return [float(rng.randint(-3, 3)) for _ in range(n)]
    raise ValueError("unknown kind %r" % kind)


def cycles_of(rainflow, series):
    return [
        {"range": rng_, "mean": mean, "count": count, "i_start": i0, "i_end": i1}
        for rng_, mean, count, i0, i1 in rainflow.extract_cycles(series)
    ]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--min-len", type=int, default=2)
    ap.add_argument("--max-len", type=int, default=500)
    ap.add_argument("--series", help="count this comma-separated series instead")
    args = ap.parse_args(argv)

    try:
        import rainflow
    except ImportError as exc:
        sys.stderr.write("rainflow module not available: %s\n" % exc)
        return EXIT_NO_MODULE

    version = getattr(rainflow, "__version__", "unknown")
    out = sys.stdout
    if args.series is not None:
        series = [float(v) for v in args.series.split(",") if v.strip()]
        cases = [("given", series)]
    else:
        if args.min_len < 1 or args.max_len < args.min_len:
            ap.error("need 1 <= --min-len <= --max-len")
        rng = random.Random(args.seed)
        cases = []
        for i in range(args.count):
            kind = KINDS[i % len(KINDS)]
            # always include the shortest lengths once
            if i < 2:
                n = args.min_len + i
            else:
                n = rng.randint(args.min_len, args.max_len)
            n = min(max(n, args.min_len), args.max_len)
            cases.append((kind, make_series(rng, kind, n)))
    for kind, series in cases:
        rec = {
            "kind": kind,
            "rainflow_version": version,
            "series": series,
            "cycles": cycles_of(rainflow, series),
        }
        out.write(json.dumps(rec) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
