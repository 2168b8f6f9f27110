"""What decoding GS1 identities costs ingestion: per EPC, per scheme, and per interned batch.

    .venv/bin/python tests/benchmarks/bench_gs1_decode.py [--epcs 5000] [--no-write]

Decoding happens once per distinct EPC, when ``intern_epcs`` first inserts it (docs/gs1.md), so
its cost is (new EPCs in a pass) x (time per decode), whatever the number of reads. This times
``decode_epc`` per scheme on distinct EPCs, and ``intern_epcs`` of the same number of new SGTIN-96
EPCs into a fresh SQLite database with the decoder and with it replaced by one that finds nothing
(the cost of interning before GS1 decoding existed). Best of three runs each, in CPU seconds of
this process (``time.process_time``: the machine is shared, so wall time would measure the other
work). Results go to the
``gs1-decode`` block of docs/gs1.md (``--no-write`` to skip).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: One EPC per scheme family, the last 8 hex digits replaced by a counter (so each is distinct);
#: TDS 2.1 worked examples otherwise.
SCHEMES = {
    "sgtin-96": "3074257BF7194E40{:08X}",
    "sscc-96": "3174257BF4499602{:08X}",
    "grai-96": "3374257BF40C0E40{:08X}",
    "giai-96": "3474257BF4000000{:08X}",
    "not GS1 (E280...)": "E2801160600002091234{:04X}",
    "SGTIN-96 header in 112 bits, tail not zero": "3000E2009A9040060AF000{:06X}",
}


def _best(runs: int, fn) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(runs):
        started = time.process_time()
        fn()
        best = min(best, time.process_time() - started)
    return best


def per_scheme(n: int) -> list[tuple[str, float, int]]:
    from shelfscan.epcs.gs1 import decode_epc

    out = []
    for name, pattern in SCHEMES.items():
        epcs = [pattern.format(i) for i in range(n)]
        decoded = sum(decode_epc(e) is not None for e in epcs)
        seconds = _best(3, lambda epcs=epcs: [decode_epc(e) for e in epcs])
        out.append((name, 1e6 * seconds / n, decoded))
    return out


def intern_cost(n: int) -> tuple[float, float]:
    """Seconds to intern ``n`` new SGTIN-96 EPCs, with GS1 decoding and without."""
    import shelfscan.epcs.service as service
    from shelfscan.db.engine import open_engine

    epcs = [SCHEMES["sgtin-96"].format(i) for i in range(n)]
    real = service.decode_epc

    def once(decoder) -> float:  # type: ignore[no-untyped-def]
        best = float("inf")
        for _ in range(3):
            with tempfile.TemporaryDirectory() as folder:
                engine = open_engine(f"sqlite:///{folder}/bench.db")
                service.decode_epc = decoder
                try:
                    with engine.begin() as connection:
                        started = time.process_time()
                        service.intern_epcs(connection, epcs)
                        best = min(best, time.process_time() - started)
                finally:
                    service.decode_epc = real
                    engine.dispose()
        return best

    return once(real), once(lambda epc: None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epcs", type=int, default=5000)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    rows = per_scheme(args.epcs)
    with_decode, without = intern_cost(args.epcs)
    command = (
        "`.venv/bin/python tests/benchmarks/bench_gs1_decode.py"
        + ("" if args.epcs == 5000 else f" --epcs {args.epcs}")
        + "`"
    )
    lines = [
        command,
        "",
        f"{args.epcs:,} distinct EPCs per row, best of 3, CPU time (CPython {platform.python_version()}, "
        f"load average {load:.1f} on 2 cores).",
        "",
        "| EPCs | decoded | CPU us per EPC |",
        "|---|---:|---:|",
        *(f"| {name} | {decoded:,} | {us:.1f} |" for name, us, decoded in rows),
        "",
        f"Interning {args.epcs:,} new SGTIN-96 EPCs into a fresh SQLite database (CPU): "
        f"{with_decode:.2f} s with GS1 decoding, {without:.2f} s without "
        f"({1e6 * (with_decode - without) / args.epcs:.0f} us more per new EPC). "
        f"On `bench_ingest.py --epcs sgtin` (2,000 tags, 10^6 reads) that is "
        f"{2000 * (with_decode - without) / args.epcs:.2f} s per pass of new tags, and nothing for a "
        "pass of tags already known.",
    ]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        from _report import replace_block

        print(f"wrote {replace_block('gs1.md', 'gs1-decode', body)}", file=sys.stderr)


if __name__ == "__main__":
    main()
