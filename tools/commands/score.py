"""`marlguard score`: offline batch scoring of a dataset, with the paper's Table 3 when truth is known."""

from __future__ import annotations

import json
import sys

from marlguard.streams.progress import progress_bar


def add_parser(sub) -> None:
    p = sub.add_parser("score", help="score a dataset offline; print Table 3 and the metrics when it has truth",
                       description="Scores every row of DATASET with the model set (per-step scores and flags, "
                       "one output row per dataset row, same order). With truth labels it prints precision | "
                       "recall per attack x setting x rate (the paper's Table 3) and AUROC, AUPRC, false-positive "
                       "rates, episode detection and delay per model.")
    p.add_argument("dataset", metavar="DATASET", nargs="+",
                   help="dataset folder(s) (or single-file datasets of version 1); several (e.g. clean and attacked test sets) are scored as one")
    p.add_argument("--models", metavar="DIR", default=None,
                   help="model set folder (from `marlguard fit`), or owner: the shipped owner's set (default: "
                   "the shipped set of the dataset's env and execution mode)")
    p.add_argument("--only", default=None, help="comma-separated subset of the set's models")
    p.add_argument("--out", metavar="FILE.parquet", help="write per-step scores and flags here")
    p.add_argument("--alarms", metavar="FILE.parquet",
                   help="write the episode alarms here, one row per alarmed episode: the alarms the live detector "
                   "raises (the set's sequential detector, first crossing)")
    p.add_argument("--json", metavar="FILE", help="write the metrics rows (and the alarms) as JSON here")
    p.add_argument("--learn-online", metavar="DIR", default=None,
                   help="replay online learning as `detect --learn-dir` does it live: in dataset order, per shard, "
                   "each learns_online model scores an episode as it is, then learns it when the set's verdicts "
                   "judged it normal; their reported scores are those, and their final state is checkpointed in "
                   "DIR (resumed from DIR when it holds one)")
    p.add_argument("--learn-gate", choices=["verdicts", "own"], default="verdicts",
                   help="with --learn-online: which episodes teach (as detect's --learn-gate)")
    p.add_argument("--learn-rate", type=float, default=1e-4, metavar="LR",
                   help="with --learn-online: online_linear's online SGD step (as detect's --learn-rate: default 1e-4, "
                   "0: its fit's)")
    p.add_argument("--learn-shards", type=int, default=1, metavar="S",
                   help="with --learn-online: the stream's shard count (a learner per shard; default 1)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="threads scoring batches at once (default: 2 when the load average leaves a core free, else 1); "
                   "the scores are the same for any number")
    p.add_argument("--force", action="store_true",
                   help="score even if the set was made for another team or execution mode")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import model_set_dir
    from marlguard.detector.offline.alarms import alarm_line, offline_alarms, write_alarms
    from marlguard.detector.offline.scoring import score_dataset, truth_report, write_scores
    from marlguard.streams.datasets.dataset import concat_datasets, read_dataset
    from marlguard.streams.errors import MarlguardError, UsageError

    torch.set_num_threads(1)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, not {args.workers}")
    ds = concat_datasets([read_dataset(p) for p in args.dataset])
    try:
        folder = model_set_dir(args.models, ds.meta["env"], ds.execution)
        ms = load_model_set(folder, args.only.split(",") if args.only else None)
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    _check_stream(args, ds, ms)
    with progress_bar(len(ds), "score", "step") as bar:
        try:
            scores, flags, attributed, w = score_dataset(ds, ms, bar, **({} if args.workers is None else {"workers": args.workers}))
        except ValueError as err:  # e.g. an episode with missing or repeated steps
            raise UsageError(f"{ds.path}: {err}") from None
    if args.learn_online:
        scores, flags = _learn_online(args, ds, ms, scores, folder)
    alarms = offline_alarms(ds, w, scores, attributed, ms)
    if args.out:
        write_scores(args.out, ds, ms, scores, flags, attributed, alarms)
        print(f"marlguard score: wrote {args.out} ({len(ds)} rows)", file=sys.stderr)
    if args.alarms:
        write_alarms(args.alarms, alarms, ms, ds)
        print(f"marlguard score: wrote {args.alarms} ({len(alarms)} alarms)", file=sys.stderr)
    rows = seq_rows = []
    if ds.has_truth:
        rows, seq_rows, text = truth_report(ds, w, scores, flags, attributed, ms)
        print(text)
    print(alarm_line(alarms, w, ms))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": rows, "sequential": seq_rows, "alarms": [_alarm_row(a) for a in alarms]}, f, indent=1)
    return 0


def _check_stream(args, ds, ms) -> None:
    """Refuses a set made for another env; another team or execution mode only with --force (warned)."""
    from marlguard.streams.errors import UsageError

    problems = ms.check_stream(ds.meta["env"], ds.meta["team_id"], ds.execution)
    if problems and (not args.force or ds.meta["env"] != ms.env):
        raise UsageError(problems[0] + ("" if ds.meta["env"] != ms.env else " (--force to score anyway)"))
    for p in problems:
        print(f"marlguard score: warning: {p}", file=sys.stderr)


def _learn_online(args, ds, ms, scores: dict, folder) -> tuple[dict, dict]:
    """The learning models' scores replaced by those of the replay (detector/offline/online_replay.py)."""
    from marlguard.detector.modelsets.online import LearnConfig, OnlineLearning, check_learn_dir
    from marlguard.detector.offline.online_replay import dataset_episodes, replay, replayed_scores
    from marlguard.streams.errors import UsageError

    check_learn_dir(args.learn_online, folder)
    if args.learn_shards < 1:
        raise UsageError(f"--learn-shards must be positive, not {args.learn_shards}")
    learning = OnlineLearning(ms.models, ms.id, LearnConfig(args.learn_gate, 0, args.learn_rate or None))
    resumed = learning.resume(args.learn_online)
    episodes = dataset_episodes(ds, ms)
    outcomes = replay(episodes, learning, args.learn_shards)
    scores = scores.updated(replayed_scores(len(ds), episodes, outcomes))  # keeps the per-agent scores
    learning.save(args.learn_online)
    taught = ", ".join(f"{n} {sum(o.taught[n] for o in outcomes)}" for n in learning.base)
    print(f"marlguard score: online learning {'resumed' if resumed else 'from the set'}: {len(outcomes)} episodes "
          f"replayed, taught {taught}; state in {args.learn_online}", file=sys.stderr)
    return scores, ms.flags(scores)


def _alarm_row(alarm) -> dict:
    from dataclasses import asdict

    row = asdict(alarm)
    del row["time_ns"]  # offline alarms have no time of their own
    return row
