"""The input fuzz suite's long run: many more file mutations than CI's.

    python3 -m benchmarks.inputs_fuzz [--examples 2000] [--seed 0]

Runs tests/test_fuzz_inputs.py's contract (every damaged master/slave pair refused
with exit 2 and the same file and line by the Python loaders, `aligner estimate` and
aligner_stream; every harmless reformatting read as the clean pair, bit for bit) over
--examples hypothesis examples drawn from --seed, and prints a table of the mutation
kinds tried and how many examples of each passed. Exit 1 at the first failure, with
hypothesis' shrunk example. About 0.1 s per example.
"""
from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, given, seed, settings

from benchmarks.harness import tests_module

tests_module("stream_helpers")                     # imported by name by the test module
fuzz_mutations = tests_module("fuzz_mutations")   # the mutations and the contract: the test's own
T = tests_module("test_fuzz_inputs")



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="aligner-fuzz-"))
    made = collections.Counter()

    def mktemp(name):
        made[name] += 1
        d = tmp / f"{name}{made[name]}"
        d.mkdir()
        return d

    clean = T.make_clean(mktemp)
    if clean["exe"] is None:
        print("note: make or gcc missing: aligner_stream is not fuzzed", file=sys.stderr)
    counts: collections.Counter = collections.Counter()
    work = tmp / "work"
    work.mkdir()

    @seed(args.seed)
    @settings(max_examples=args.examples, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutation=fuzz_mutations.mutations())
    def run(mutation):
        T.check_mutation(mutation, clean, work)
        counts[(mutation.kind.split(":")[0], mutation.benign)] += 1

    t0, w0 = time.process_time(), time.perf_counter()
    try:
        run()
    except AssertionError as exc:  # hypothesis has shrunk and printed the example
        print(f"FAILED after {sum(counts.values())} passing examples: {exc}", file=sys.stderr)
        return 1
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    total = sum(counts.values())
    print(f"{total} examples passed in {wall:.1f} s wall, {cpu:.1f} s CPU of this process (aligner_stream "
          f"runs in its own; {wall / max(total, 1):.3f} s wall each); "
          f"aligner_stream {'included' if clean['exe'] is not None else 'not built'}; seed {args.seed}\n")
    print("| mutation | class | examples |")
    print("|---|---|---|")
    for (kind, benign), n in sorted(counts.items(), key=lambda kv: (not kv[0][1], kv[0][0])):
        print(f"| {kind} | {'harmless' if benign else 'damaging'} | {n} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
