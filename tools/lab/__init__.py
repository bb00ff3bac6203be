"""Work that needs both sides (generator and detector): evaluation, sweeps, benchmarks, shipping."""
