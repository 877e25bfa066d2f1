"""The benchmarks behind `circumnav bench runtime`."""
