"""Benchmarks: each module (env, train, ga) has `add_args(parser)` and `run(args) -> int`.
They print a table of figures measured side by side in one run and write it as JSON."""
