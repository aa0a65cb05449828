"""Whether bfloat16 pays on this machine: one GRU step's matmul in float32 and in bfloat16.

The fast training path's bfloat16 matmuls are 3x faster than float32 on a CPU with AMX-BF16 and
several times *slower* on one that emulates bfloat16 (AVX2 only), so ``compute_dtype: auto``
decides by the hardware (``hdril.models.fused.native_bfloat16``). This prints what ``auto``
picks and the throughput that justifies it: ``F.linear`` of a (B, 533) input by a 1536 x 533
weight, the shape of one decoder GRU step at hidden size 512, median of ``--repeats`` timings.

    .venv/bin/python bench/matmul_dtype.py --threads 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch
import torch.nn.functional as F

from hdril.models.fused import native_bfloat16, torch_dtype


def gflops(batch: int, dtype: torch.dtype, calls: int, repeats: int) -> float:
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(batch, 533, generator=generator).to(dtype)
    w = torch.randn(1536, 533, generator=generator).to(dtype)
    for _ in range(3):
        F.linear(x, w)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            F.linear(x, w)
        times.append((time.perf_counter() - start) / calls)
    return 2 * batch * 533 * 1536 / statistics.median(times) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--batches", type=int, nargs="+", default=[16, 64, 256])
    parser.add_argument("--calls", type=int, default=50, help="calls per timing")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cpu = torch.device("cpu")
    load = os.getloadavg()
    print(
        f"# torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, "
        f"native bfloat16: {native_bfloat16(cpu)}, compute_dtype auto -> "
        f"{str(torch_dtype('auto', cpu)).removeprefix('torch.')}; {args.threads} thread(s), "
        f"load average {load[0]:.1f}"
    )
    print("| batch | float32 GFLOP/s | bfloat16 GFLOP/s | bfloat16 / float32 |")
    print("|---|---|---|---|")
    for batch in args.batches:
        f32 = gflops(batch, torch.float32, args.calls, args.repeats)
        bf16 = gflops(batch, torch.bfloat16, args.calls, args.repeats)
        print(f"| {batch} | {f32:.1f} | {bf16:.1f} | {bf16 / f32:.2f} |")


if __name__ == "__main__":
    main()
