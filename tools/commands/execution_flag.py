"""The ``--execution`` and ``--secret-file`` flags of the commands that run a team (generator/rollout/execution.py)."""

from __future__ import annotations


def add_execution_flag(p) -> None:
    """``--execution soft|sampled`` on parser ``p`` (default sampled: the paper's execution; shipped artifacts exist for both modes)."""
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, EXECUTIONS

    p.add_argument("--execution", choices=EXECUTIONS, default=DEFAULT_EXECUTION,
                   help="how the team's policy is executed: sampled, a one-hot draw from pi per agent and step (from "
                        "streams keyed by a run secret that is never recorded); soft, the policy's own vector, "
                        f"which reveals pi (default {DEFAULT_EXECUTION}; the shipped tables, black-box models and "
                        "adversarial policies exist for both modes and a run loads its own mode's; an artifact "
                        "made for the other mode is refused)")


def add_secret_flag(p) -> None:
    """``--secret-file PATH`` on parser ``p``: the user-held run secret (generator/rollout/secret_file.py)."""
    p.add_argument("--secret-file", metavar="PATH", default=None,
                   help="a key file you hold (one line of 32-128 hex digits, e.g. from `openssl rand -hex 32`) "
                        "that keys every random stream of the run (execution draws, when attacks fire) and the "
                        "default run id; it is never recorded, published or logged. Without it the documented "
                        "lab secret applies: runs are reproducible by anyone, a detector that reads the code "
                        "included")


def secret_of(args) -> int | None:
    """The secret of ``--secret-file`` (None: the documented lab secret); UsageError for a bad file."""
    if args.secret_file is None:
        return None
    from marlguard.generator.rollout.secret_file import read_secret_file

    return read_secret_file(args.secret_file)


def stream_execution_default() -> str:
    """The execution mode `detect` and `record` assume of the episodes they subscribe to when --execution is
    not given, which picks the shipped model set they load before any record arrives: the one place that
    decides it, the generator's default mode (what a `generate` run without --execution streams). Begin
    records of schema 2 carry the mode; one of another mode is rejected `execution_mismatch`."""
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

    return DEFAULT_EXECUTION


def add_stream_execution_flag(p) -> None:
    """``--execution soft|sampled`` of a command that reads streamed episodes: it picks the shipped model set
    of that mode, and a --models set fitted on the other mode is refused."""
    from marlguard.generator.rollout.execution import EXECUTIONS

    default = stream_execution_default()
    p.add_argument("--execution", choices=EXECUTIONS, default=default,
                   help="how the generator executes the team in the streamed episodes (its --execution): picks the "
                        "shipped model set fitted on that mode; a --models set of the other mode is refused "
                        f"(default {default}, the generator's default, until begin records carry the mode)")
