"""Baseline for the recorder benchmark: the PyPI `mcap` writer writing the same small JSON
messages (zstd chunks of 1 MiB).

usage: bench_writer.py N OUT.mcap   -> prints "elapsed_s <seconds>"
"""

import json
import sys
import time

from mcap.writer import CompressionType, Writer


def main():
    n, out = int(sys.argv[1]), sys.argv[2]
    payloads = [json.dumps({"step": i, "values": [0.5, -1.25, 3.0, float(i % 97), 0.0, 1.0, 2.0, 4.0]},
                           separators=(",", ":")).encode() for i in range(min(n, 4096))]
    with open(out, "wb") as f:
        t0 = time.perf_counter()
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        schema = w.register_schema("mulligan.Observation", "jsonschema", b'{"type":"object"}')
        ch = w.register_channel("/mulligan/observation", "json", schema)
        for i in range(n):
            w.add_message(ch, log_time=i, data=payloads[i % len(payloads)], publish_time=i, sequence=i)
        w.finish()
        elapsed = time.perf_counter() - t0
    print(f"elapsed_s {elapsed}")


if __name__ == "__main__":
    main()
