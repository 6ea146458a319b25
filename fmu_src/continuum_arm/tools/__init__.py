"""Developer commands: benchmarks, the soak, demonstrations and checks of the library on many cases.

- `bench`, `bench_measure`, `bench_fmus` (with its C host, bench_host.c), `bench_threads`: the speed
  figures, each a ratio against a baseline measured in the same run.
- `soak`: an hour of simulated time and instantiate/free cycles of the FMU in one process.
- `identify_demo`, `identify_hard`: proofs of `identify` on data it did not see and on hard data.
- `reach_check`: `pressures_for` on many random targets.

No layer of the library imports this one; only the command line (`cli`) does.

Layers it may import: all.
"""
