#!/usr/bin/env python3
"""Compare kernel rates of two (or more) builds on a noisy machine.

Runs `BINARY bench kernels --filter FILTER --shapes SHAPES --reps 5` for
each configuration in turn, ROUNDS times interleaved (a, b, b, a, a, b ...), and
prints per kernel the median and the best of the rates each configuration
reached. Interleaving keeps a slow phase of the machine from landing on one
side only; the best of the medians is the least disturbed figure.

    python3 tools/bench_ab.py ROUNDS FILTER SHAPES LABEL=BINARY[@ENV=VALUE] ...

For example, the build at the start of a change against the current one:

    python3 tools/bench_ab.py 3 conv3x3 all before=/tmp/geo_before after=target/release/geoaware

or one binary under two settings:

    python3 tools/bench_ab.py 3 bwd_w demo auto=target/release/geoaware plain=target/release/geoaware@GEOAWARE_KERNELS=plain
"""

import os
import re
import statistics
import subprocess
import sys

ROW = re.compile(r"^(\S.*?)\s{2,}([0-9.]+)\s+([0-9.]+) (GFLOP/s|GB/s)\s*$")


def parse_config(arg):
    if "=" not in arg:
        sys.exit(f"bench_ab: '{arg}' is not LABEL=BINARY[@ENV=VALUE]")
    label, rest = arg.split("=", 1)
    env = {}
    if "@" in rest:
        binary, setting = rest.split("@", 1)
        if "=" not in setting:
            sys.exit(f"bench_ab: '{setting}' in '{arg}' is not ENV=VALUE")
        key, value = setting.split("=", 1)
        env[key] = value
    else:
        binary = rest
    if not os.access(binary, os.X_OK):
        sys.exit(f"bench_ab: '{binary}' (configuration '{label}') is not an executable file")
    return label, binary, env


def main():
    if len(sys.argv) < 5:
        sys.exit(__doc__)
    try:
        rounds = int(sys.argv[1])
    except ValueError:
        sys.exit(f"bench_ab: ROUNDS must be a whole number, got '{sys.argv[1]}'")
    filt, shapes = sys.argv[2], sys.argv[3]
    configs = [parse_config(a) for a in sys.argv[4:]]
    rates = {}
    order = []
    for r in range(rounds):
        # Every other round in reverse: the first run of a round was seen to
        # be faster, so no configuration always goes first.
        for label, binary, env in configs if r % 2 == 0 else configs[::-1]:
            run_env = dict(os.environ, **env)
            run_env.setdefault("XDG_RUNTIME_DIR", "/tmp")
            cmd = [binary, "bench", "kernels", "--filter", filt, "--shapes", shapes, "--reps", "5"]
            out = subprocess.run(cmd, capture_output=True, text=True, env=run_env)
            if out.returncode != 0:
                sys.exit(f"bench_ab: {' '.join(cmd)} failed:\n{out.stderr}")
            for line in out.stdout.splitlines():
                m = ROW.match(line)
                if m:
                    name = " ".join(m.group(1).split())
                    if name not in order:
                        order.append(name)
                    rates.setdefault(name, {}).setdefault(label, []).append(float(m.group(3)))
    labels = [c[0] for c in configs]
    print("| kernel | " + " | ".join(f"{l} median | {l} best" for l in labels) + " |")
    print("|---|" + "---:|---:|" * len(labels))
    for name in order:
        cells = []
        for l in labels:
            v = rates[name].get(l, [])
            cells.append(f"{statistics.median(v):.1f} | {max(v):.1f}" if v else "- | -")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
