"""The benchmarks behind `marlguard bench`."""
