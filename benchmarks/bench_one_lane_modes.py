"""Is a slow one-lane figure of ``bench_replay.py`` the code or the host? (docs/kernels.md,
"The one-lane long run's two modes").

Runs ``bench_replay.kernel_steps_per_s``'s loop (a synthetic year at 1 s, one lane of the
default site, ``hold_and_input`` + ``PrescribedLanes.run`` per day chunk) ``--calls`` times
and, before and after every day chunk, two short probes that touch no memory: ``issue`` (eight
independent integer chains: its time grows when the physical core's issue ports are shared,
e.g. with a busy hyperthread sibling outside this VM) and ``clock`` (one dependent chain of
floating-point multiply-adds: its time follows the core clock only), each chunk's probe the mean
of the two.
Thread CPU time of each. Prints per call the kernel's steps per CPU-second (input preparation
included, as ``bench_replay.py``) and the probes' medians, then the chunks counted by kernel
(slow: > 1.25 × its 10th percentile) and by ``issue`` probe (slow: > 1.15 × its 10th
percentile), with the medians of each class.
Run: .venv/bin/python benchmarks/bench_one_lane_modes.py [--days 365] [--calls 8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

from bench_replay import write_year

PROBE_ITERATIONS = 300_000     #: ≈ 0.3 ms per probe on this host


@njit(cache=True)
def issue_probe(n, seed):
    """Eight independent xor-add chains, n iterations: bound by the core's issue width."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = seed
    for i in range(n):
        a0 = (a0 ^ i) + 1
        a1 = (a1 ^ i) + 3
        a2 = (a2 ^ i) + 5
        a3 = (a3 ^ i) + 7
        a4 = (a4 ^ i) + 9
        a5 = (a5 ^ i) + 11
        a6 = (a6 ^ i) + 13
        a7 = (a7 ^ i) + 15
    return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7


@njit(cache=True)
def clock_probe(n, x):
    """One dependent multiply-add chain, n iterations: bound by latency, i.e. the clock."""
    for _ in range(n):
        x = x * 0.9999999 + 1e-7
    return x


def thread_ns(f, *args) -> float:
    t = time.thread_time()
    f(*args)
    return (time.thread_time() - t) * 1e9


def one_call(year: Path, k: int) -> tuple[float, np.ndarray]:
    """kernel_steps_per_s(year, 1)'s loop with the probes around each day chunk: (steps per
    CPU-second of the kernel and its input, rows of (kernel ns/step, issue ns, clock ns))."""
    from dcffr.io.frequency import read_frequency
    from dcffr.models.datacenter import DataCenter
    from dcffr.prescribed.engine import PrescribedLanes
    from dcffr.replay.run import hold_and_input

    rec = read_frequency(year)
    lanes = PrescribedLanes([DataCenter()], 1.0)
    hold, df = hold_and_input(rec, 0, 3600, "hold")
    lanes.run(df, hold)                                        # compile / load
    lanes = PrescribedLanes([DataCenter()], 1.0)
    out, chunk, rows, total = None, 86400, [], 0.0
    probe = lambda a: (thread_ns(issue_probe, PROBE_ITERATIONS, a + k) / PROBE_ITERATIONS,
                       thread_ns(clock_probe, PROBE_ITERATIONS, 1.0 + a * 1e-12) / PROBE_ITERATIONS)
    for a in range(0, rec.samples, chunk):
        before = probe(a)
        t = time.thread_time()
        hold, df = hold_and_input(rec, a, min(a + chunk, rec.samples), "hold")
        out = lanes.run(df, hold, out)
        dt = time.thread_time() - t
        total += dt
        after = probe(a + 1)
        rows.append((dt / hold.size * 1e9, 0.5 * (before[0] + after[0]),
                     0.5 * (before[1] + after[1])))
    return rec.samples / total, np.array(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--days", type=int, default=365)
    parser.add_argument("--calls", type=int, default=8)
    args = parser.parse_args()
    issue_probe(10, 1)
    clock_probe(10, 1.0)
    print(f"load average {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        year, _ = write_year(Path(tmp), args.days)
        chunks = []
        for k in range(args.calls):
            rate, rows = one_call(year, k)
            chunks.append(rows)
            print(f"call {k}: {rate / 1e6:5.1f} M steps per CPU-s; probes: issue "
                  f"{np.median(rows[:, 1]):.3f}, clock {np.median(rows[:, 2]):.3f} ns/iteration",
                  flush=True)
    rows = np.concatenate(chunks)
    slow_kernel = rows[:, 0] > 1.25 * np.percentile(rows[:, 0], 10)
    slow_issue = rows[:, 1] > 1.15 * np.percentile(rows[:, 1], 10)
    for kname, ks in (("kernel fast", ~slow_kernel), ("kernel slow", slow_kernel)):
        for iname, js in (("issue fast", ~slow_issue), ("issue slow", slow_issue)):
            sel = ks & js
            if sel.any():
                k, i, c = np.median(rows[sel], axis=0)
                print(f"{kname}, {iname}: {sel.sum():5d} chunks, kernel {k:5.1f} ns/step, "
                      f"issue {i:.3f}, clock {c:.3f} ns/iteration")
    print(f"load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
