"""Run the speed benchmarks in bench/ (each prints figures and ratios measured side by side).

`bevfg bench` lists them; `bevfg bench NAME [ARGS...]` runs bench/bench_NAME.py with the
remaining arguments, e.g. `bevfg bench graph --frames 600`. Benchmarks are never run by
the tests; their results are recorded in docs/.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def available() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(BENCH_DIR.glob("bench_*.py"))}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", help="benchmark name (bench/bench_NAME.py); omit to list them")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark")


def run(args: argparse.Namespace) -> int:
    from bevfg.errors import BevfgError

    benches = available()
    if not args.name:
        for name, path in benches.items():
            doc = path.read_text().split('"""')[1].strip().splitlines()[0] if '"""' in path.read_text() else ""
            print(f"{name:<10} {doc}")
        return 0
    if args.name not in benches:
        raise BevfgError(f"no benchmark {args.name!r} (have: {', '.join(benches)})")
    return subprocess.call([sys.executable, str(benches[args.name]), *args.args])
