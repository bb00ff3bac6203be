"""``marlguard export-policy``: a team's actors as one ONNX graph of log pi per agent, with a JSON sidecar.

Registered by tools/cli.py through ``add_parser(sub)``; the subparser's ``func`` is ``run``.
"""

from __future__ import annotations

import argparse
import shlex
import sys

_HELP = """\
Export the good agents' actors of a MADDPG team (the shipped team of --env, or --team DIR) as one ONNX
graph: one input obs_<agent> (batch, obs size) and one output log_pi_<agent> (batch, 5) per agent, with
log pi(a|o) = log_softmax(mu(o) / T) over the primitives (no-op, -x, +x, -y, +y), the batch dimension
dynamic. --with-adversary exports the environment's adversary too (deception's adversary_0).
Beside FILE.onnx, FILE.json says what the graph holds: env, agents (names, indices, roles, observation
sizes, input and output names), primitive order, temperature, the execution map (executed =
min(1, action_gain * pi)), opset, the team id (sha256 of team.pt), the ONNX file's sha256, the exporter.
A defender loads the pair without marlguard's generator (marlguard.detector.models.policy_file, onnxruntime).
"""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("export-policy", help="a team's policy as an ONNX graph of log pi with a JSON sidecar",
                       description=_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", choices=("spread", "deception"),
                   help="the environment (with --team: checked against the team's)")
    p.add_argument("--team", metavar="DIR", help="team directory (default: the shipped team of --env)")
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="the graph; its sidecar is FILE.json")
    p.add_argument("--with-adversary", action="store_true", help="export the environment's adversary too")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from marlguard.generator.maddpg.export import export_policy, sidecar_path
    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.streams.errors import UsageError

    if args.team is None and args.env is None:
        raise UsageError("say which team: --env E (the shipped team) or --team DIR")
    team = load_team(args.team, env=args.env) if args.team else load_shipped(args.env)
    command = "marlguard " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if "export-policy" in sys.argv[1:] \
        else None
    meta = export_policy(team, args.out, with_adversary=args.with_adversary, command=command)
    print(f"policy of team {meta['team_id'][:16]} ({meta['env']}: {', '.join(a['name'] for a in meta['agents'])}) "
          f"written to {args.out} (sha256 {meta['onnx_sha256'][:16]}) with its sidecar {sidecar_path(args.out)}")
    return 0
