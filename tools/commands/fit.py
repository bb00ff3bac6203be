"""`marlguard fit`: train a detector model set from datasets."""

from __future__ import annotations

import sys
from pathlib import Path

# The registry lists the models by name without importing one (no torch or scikit-learn for --help).
from marlguard.detector.models.registry import DEFAULT_MODELS, model_names


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="train a detector model set from clean (+ attacked) datasets",
                       description="Trains the chosen models on the --data datasets (clean episodes, and for "
                       "supervised models attacked ones too), calibrates each model's threshold for --fpr on "
                       "clean validation episodes (--validation, or clean episodes held out by episode) and "
                       "saves the model set. Datasets of the detector_test seed range are refused.")
    default = ",".join(DEFAULT_MODELS)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--data", nargs="+", required=True, metavar="FILE", help="training datasets (Parquet)")
    p.add_argument("--validation", metavar="FILE", help="clean validation dataset for the thresholds")
    p.add_argument("--models", default=default,
                   help=f"comma-separated, of: {', '.join(model_names())} (default {default})")
    p.add_argument("--primary", metavar="MODEL", default=None,
                   help="the model whose flag is the set's verdict (default: the ensemble if fitted, else the "
                   "first of --models)")
    p.add_argument("--fpr", type=float, default=0.01, help="false-positive rate on clean validation steps (default 0.01)")
    p.add_argument("--epochs", type=int, default=4, help="training epochs of the networks (default 4)")
    p.add_argument("--hidden", type=int, default=None,
                   help="hidden units of the networks (default: each model's own, 32 for the ensemble)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", metavar="FILE.onnx", default=None,
                   help="an exported team policy (marlguard export-policy), for policy_check")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the model set")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from marlguard.detector.modelsets.training import FitConfig
    from marlguard.tools.lab.fit import FitJob, fit_datasets

    torch.set_num_threads(1)
    cfg = FitConfig(models=tuple(m.strip() for m in args.models.split(",") if m.strip()), primary=args.primary,
                    fpr=args.fpr, seed=args.seed, epochs=args.epochs, hidden=args.hidden, policy=args.policy,
                    extra={"created_by": " ".join(sys.argv)})
    ms = fit_datasets(FitJob(args.env, tuple(args.data), args.out, cfg, args.validation))
    thresholds = ", ".join(f"{n} {m.threshold_:.4g}" for n, m in ms.models.items())
    print(f"marlguard fit: model set {ms.id} for {ms.env} team {ms.team_id[:12]} -> {Path(args.out)} (thresholds: {thresholds})")
    return 0
