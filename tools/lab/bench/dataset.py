"""Dataset benchmark: `marlguard generate` of many clean spread episodes to a dataset folder and `marlguard
score` of it with the shipped model set, beside the same for 220,000 steps in the same run (the baseline).

Both commands run as child processes, so each figure is a real process's: its wall time and its peak
resident set (``ru_maxrss`` of that child, from ``os.wait4``). Generation speed is the command's own
figure (rollouts and writing, without the interpreter's start); scoring speed is steps over the child's
wall time less that of scoring a 1,000-step dataset (start-up: the interpreter, torch, the model set);
scoring writes the per-step scores file, as a user's `score --out` does. The same over the child's CPU time
(user + system) is beside it: a figure that another busy process on the machine hardly moves.
Last, the large dataset's tables are opened by pyarrow with its default limits, and counted by duckdb
when it is installed (a dev dependency).
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.procs import marlguard_cmd

BASELINE_EPISODES = 8_800  # 220,000 steps
LARGE_EPISODES = 200_000  # 5,000,000 steps: demo/bench_offline holds exactly as many seeds
QUICK_EPISODES = 20_000


@dataclass
class ChildRun:
    seconds: float
    cpu_seconds: float  # user + system: what the child itself used, however busy the machine was
    peak_rss_mib: float
    output: str  # stdout, then stderr


def run_child(*args: str) -> ChildRun:
    """Runs ``marlguard ARGS`` to its end; its wall time, peak RSS and output (RuntimeError if it failed)."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(marlguard_cmd(*args), stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
        out.seek(0)
        err.seek(0)
        output = out.read() + err.read()
        if proc.returncode != 0:
            raise RuntimeError(f"marlguard {' '.join(args)} failed ({proc.returncode}): {output[-500:]}")
        cpu = usage.ru_utime + usage.ru_stime
        return ChildRun(seconds, cpu, usage.ru_maxrss / 1024, output)  # ru_maxrss: KiB on Linux


def generate(folder: Path, name: str, episodes: int) -> tuple[Path, float]:
    """(the dataset, generation steps/s as the command reports its own time)."""
    path = folder / name
    seed = seed_range("demo/bench_offline").take(episodes).start
    run = run_child("generate", "--env", "spread", "--episodes", str(episodes), "--seed", str(seed), "--out", str(path))
    seconds = float(re.search(r"steps\) in ([0-9.]+) s", run.output).group(1))
    return path, episodes * 25 / seconds


def score(path: Path) -> ChildRun:
    """`marlguard score` of the dataset with the shipped set of its mode, its per-step scores written beside it."""
    out = path.with_name(f"{path.name}-scores.parquet")
    return run_child("score", str(path), "--out", str(out))


def open_checks(path: Path) -> list[str]:
    """How plain readers open the dataset's two tables (pyarrow's default limits; duckdb if installed)."""
    import pyarrow.parquet as pq

    lines = []
    for name in ("steps.parquet", "episodes.parquet"):
        meta = pq.ParquetFile(path / name).metadata  # default thrift limits: raises if the footer is too large
        lines.append(f"{name}: {meta.num_rows:,} rows, footer {meta.serialized_size / 1024:,.0f} KiB, "
                     f"{meta.num_row_groups} row groups, opened by pyarrow's defaults")
    try:
        import duckdb
    except ImportError:
        return [*lines, "duckdb: not installed (pip install -e '.[dev]')"]
    counts = [duckdb.connect().execute(f"SELECT count(*) FROM '{path / n}'").fetchall()[0][0] for n in ("steps.parquet", "episodes.parquet")]
    return [*lines, f"duckdb: {counts[0]:,} steps, {counts[1]:,} episodes"]


def run_dataset_bench(quick: bool = False) -> None:
    large = QUICK_EPISODES if quick else LARGE_EPISODES
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-dataset-") as tmp:
        folder = Path(tmp)
        tiny, _ = generate(folder, "tiny", 40)
        start_up = score(tiny)
        rows = []
        for label, episodes in (("baseline", BASELINE_EPISODES), ("large", large)):
            path, gen_rate = generate(folder, label, episodes)
            rows.append((label, episodes * 25, gen_rate, score(path)))
        checks = open_checks(path)
    print(f"datasets (spread, clean episodes of the shipped team, child processes; score start-up {start_up.seconds:.1f} s, "
          f"{start_up.cpu_seconds:.1f} CPU s, taken off the score throughputs)")
    print(f"  {'run':10s} {'steps':>10s} {'generate steps/s':>17s} {'score s':>8s} {'steps/s':>9s} "
          f"{'steps/CPU s':>12s} {'score peak RSS':>15s}")
    rates = []
    for label, steps, gen_rate, scored in rows:
        rate = steps / max(scored.seconds - start_up.seconds, 1e-9)
        cpu_rate = steps / max(scored.cpu_seconds - start_up.cpu_seconds, 1e-9)
        rates.append((rate, cpu_rate))
        print(f"  {label:10s} {steps:10,d} {gen_rate:17,.0f} {scored.seconds:8.1f} {rate:9,.0f} {cpu_rate:12,.0f} "
              f"{scored.peak_rss_mib:11,.0f} MiB")
    (base, base_cpu), (big, big_cpu) = rates
    print(f"  large / baseline score throughput: {big / base:.2f} by wall time, {big_cpu / base_cpu:.2f} by CPU time "
          "(target >= 0.90); peak RSS target <= 4 GiB; generate target >= 100,000 steps/s")
    for line in checks:
        print(f"  {line}")
