"""The planning oracle beside the adversarial policy on deception's paired sweep seeds (tools/lab/oracle_bound.py):

    python -m marlguard.tools.commands.oracle_bound [--episodes 200] [--oracle SAMPLES:BASE:DEPTH[:SETTING] ...]
                                                   [--skip N] [--rate R] [--json FILE]

Runs the clean team, the white adversarial policy and each oracle at --rate (default 1; oracles: 16
continuations, depth 1, the bases "repeat" and "adversarial", white-box; SETTING "black": the black-box
oracle in the attacker's imagination, on the shipped sampled black-box models) under sampled execution on the
first --episodes seeds of the sweeps range; prints one markdown table (drops with their paired 95 % intervals,
the paired difference to the adversarial policy, a black oracle's paired difference to the white one of the
same BASE:DEPTH (any SAMPLES) where that runs too, the team reward's decomposition).
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.oracle_bound", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200, help="paired episodes (default 200)")
    p.add_argument("--oracle", nargs="+", default=["16:repeat:1", "16:adversarial:1"], metavar="SAMPLES:BASE:DEPTH[:SETTING]",
                   help="oracles to run (default 16:repeat:1 16:adversarial:1; SETTING white (default) or black)")
    p.add_argument("--skip", type=int, default=0,
                   help="start at episode SKIP of the sweeps range (default 0: the sweep's own episodes)")
    p.add_argument("--rate", type=float, default=1.0, help="attack rate of every attack (default 1)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON here")
    p.add_argument("--imagination", type=int, metavar="EPISODES",
                   help="instead: the black oracle's imagined branch values beside the true ones at steps 2, 6, 10, 14, "
                        "18 of EPISODES clean episodes, with the first SAMPLES of --oracle (tools/lab/oracle_imagination.py)")
    return p


def _oracle(spec: str, rate: float, team):
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.blackbox import load_for_team
    from marlguard.streams.errors import UsageError

    try:
        samples, base, depth, *rest = spec.split(":")
        setting = rest[0] if rest else "white"
        if len(rest) > 1:
            raise ValueError("too many fields")
        attack = make_attack("oracle", rate, setting, samples=int(samples), base=base, depth=int(depth))
    except ValueError as err:
        raise UsageError(f"--oracle {spec!r}: expected SAMPLES:BASE:DEPTH[:SETTING] ({err})") from None
    name = f"oracle K={samples} {base} d{depth}"
    if setting == "black":
        return f"{name} black", attack.use_replica(load_for_team(team, execution="sampled"))
    return name, attack


def _imagination(team, args) -> int:
    from marlguard.generator.blackbox import load_for_team
    from marlguard.tools.lab.oracle_imagination import imagination_check, markdown

    samples = int(args.oracle[0].split(":")[0]) if args.oracle else 16
    models = load_for_team(team, execution="sampled")
    rows = [{**r, "policies": "replicas"} for r in imagination_check(team, models, (2, 6, 10, 14, 18), args.imagination,
                                                                      samples)]
    rows += [{**r, "policies": "true (diagnostic)"} for r in imagination_check(
        team, models, (2, 6, 10, 14, 18), args.imagination, samples, true_policies=True)]
    print(markdown(rows))
    if args.json:
        from marlguard.streams.artifacts import write_json

        write_json(args.json, rows, indent=1)
    return 0


def _versus(names: list[str]) -> dict[str, str]:
    """Each black oracle's white counterpart: the first white oracle of the same base and depth (any K)."""
    strip = lambda n: " ".join(w for w in n.split() if not w.startswith("K="))  # noqa: E731
    white = {strip(n): n for n in reversed(names) if n.startswith("oracle") and not n.endswith(" black")}
    return {n: white[strip(n)[: -len(" black")]] for n in names
            if n.endswith(" black") and strip(n)[: -len(" black")] in white}


def run(args) -> int:
    import torch

    from marlguard.generator.attacks import make_attack
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.tools.lab.oracle_bound import markdown, oracle_bound

    torch.set_num_threads(1)
    team = load_shipped("deception")
    if args.imagination:
        return _imagination(team, args)
    attacks = [("adversarial", make_attack("adversarial", args.rate))] + [_oracle(s, args.rate, team) for s in args.oracle]
    versus = _versus([n for n, _ in attacks])
    rows = oracle_bound(team, attacks, args.episodes, args.skip, versus)
    print(markdown(rows))
    if args.json:
        from marlguard.streams.artifacts import write_json

        write_json(args.json, rows, indent=1)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("oracle_bound", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
