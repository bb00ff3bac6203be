"""`marlguard inspect`: what a recording of a flagged episode holds, read back with rerun's reader and query API."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("inspect", help="summarise Rerun recordings of flagged episodes (--view opens the viewer)",
                       description="Reads each recording (a .rrd file, or every .rrd in a folder) back with rerun's "
                       "own reader and query API and prints the episode, why and when it was flagged, and each "
                       "model's highest score against its threshold. --view opens the Rerun viewer on them.")
    p.add_argument("path", metavar="FILE.rrd|DIR")
    p.add_argument("--view", action="store_true", help="open the Rerun viewer (needs a display)")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.detector.recording.inspect import RecordingError, read_recording
    from marlguard.streams.errors import UsageError

    path = Path(args.path)
    files = sorted(path.glob("*.rrd")) if path.is_dir() else [path]
    if not path.exists() or not files:
        raise UsageError(f"{path}: no recording there")
    failed = 0
    for f in files:
        try:
            s = read_recording(f)
        except RecordingError as err:
            print(f"marlguard inspect: error: {err}", file=sys.stderr)
            failed += 1
            continue
        print(f"{f.name}: {s.recording_id}, {s.steps} steps, first flag at step {s.first_flag}, "
              f"{len(s.flags)} flagged steps")
        for model, (top, threshold) in s.scores.items():
            print(f"  {model:16s} max score {top:10.4g}  threshold {threshold:10.4g}")
        for line in s.summary.strip().splitlines()[2:]:
            print(f"  {line}")
    if args.view and files:
        subprocess.Popen([sys.executable, "-m", "rerun", *map(str, files)])
    return 2 if failed else 0
