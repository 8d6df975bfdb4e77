# micro-benchmarks
