"""The lab: library work behind the `marlguard` subcommands, which may hold both sides (generator and
detector) and the true team: generating datasets, the detector evaluation protocol, sweeps, the adversary's
measured damage, calibration tables, model-set fitting and shipping, the teams' clean metrics, the paper's
reference tables, reproducing the results documents, benchmarks. Functions and classes take typed dataclass
configs and return results; they log progress and raise marlguard's errors; no argparse, no printing."""
