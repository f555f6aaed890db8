"""Benchmarks as library functions: each module's `measure(...)` (bench ga's `run(...)`) takes the
scenario and its sizes as arguments with their defaults in the signature, prints its figures beside
what it is compared with in the same run, and returns them as a dict. `cli/bench_cmd.py` makes
their flags."""
