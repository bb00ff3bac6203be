"""`marlguard fit`: train a detector model set from datasets."""

from __future__ import annotations

import sys

MODELS = "ensemble, binary_lstm, predictive_lstm, dense, random_forest, svm, knn, online_hst, online_linear, action_only"


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="train a detector model set from clean (+ attacked) datasets",
                       description="Trains the chosen models on the --data datasets (clean episodes, and for "
                       "supervised models attacked ones too), calibrates each model's threshold for --fpr on "
                       "clean validation episodes (--validation, or clean episodes held out by episode) and "
                       "saves the model set. Datasets of the detector_test seed range are refused.")
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--data", nargs="+", required=True, metavar="FILE", help="training datasets (Parquet)")
    p.add_argument("--validation", metavar="FILE", help="clean validation dataset for the thresholds")
    p.add_argument("--models", default="ensemble", help=f"comma-separated, of: {MODELS} (default ensemble)")
    p.add_argument("--fpr", type=float, default=0.01, help="false-positive rate on clean validation steps (default 0.01)")
    p.add_argument("--epochs", type=int, default=4, help="training epochs of the torch models (default 4)")
    p.add_argument("--hidden", type=int, default=None,
                   help="hidden units of the torch models (default: each model's own, 32 for the ensemble)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the model set")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from marlguard.detector.modelsets.training import FitConfig, fit_model_set
    from marlguard.streams.datasets.dataset import read_dataset

    torch.set_num_threads(1)
    train = [read_dataset(p) for p in args.data]
    validation = read_dataset(args.validation) if args.validation else None
    for d in train + ([validation] if validation else []):
        if d.meta["env"] != args.env:
            print(f"marlguard fit: error: {d.path} is a {d.meta['env']} dataset, not {args.env}", file=sys.stderr)
            return 2
    cfg = FitConfig(models=tuple(m.strip() for m in args.models.split(",") if m.strip()), fpr=args.fpr,
                    seed=args.seed, epochs=args.epochs, hidden=args.hidden, extra={"created_by": " ".join(sys.argv)})
    try:
        ms = fit_model_set(train, validation, cfg)  # what it fits is logged on stderr
    except ValueError as err:
        print(f"marlguard fit: error: {err}", file=sys.stderr)
        return 2
    folder = ms.save(args.out)
    thresholds = ", ".join(f"{n} {m.threshold_:.4g}" for n, m in ms.models.items())
    print(f"marlguard fit: model set {ms.id} for {ms.env} team {ms.team_id[:12]} -> {folder} (thresholds: {thresholds})")
    return 0
