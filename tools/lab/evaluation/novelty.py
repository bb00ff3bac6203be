"""What is really new in each attack x setting, relative to the attack the supervised models trained on.

The shipped sets' supervised models saw clean episodes and the random white-box attack at 50 % (TRAINED).
Calling every other cell "unseen" overstates some: the timed attack overrides exactly as the random one does
and differs only in when. Each attack declares its ``timing``, its ``ranking`` per setting and its
``override_shape`` (generator/attacks/base.py); a cell is tagged with the aspects that differ from TRAINED's
under the same execution mode:

    timing           the firing rule differs
    ranking source   what picks the override's primitive differs (another ranking, or the same one from
                     another source: the replica's pi instead of the true pi)
    override shape   the override is formed differently from the executed vector (never under sampled
                     execution, where every override is a one-hot)

no tag: the trained attack (at another rate: "rate only"). An attack that declares nothing is "undeclared".
The table is derived from the registry, never listed by hand.
"""

from __future__ import annotations

TRAINED = ("random", "white", 0.5)
"""(attack, setting, rate) of the shipped sets' attacked training episodes (their manifests' "train")."""
ASPECTS = ("timing", "ranking source", "override shape")


def aspects(attack: str, setting: str, execution: str, trained: tuple = TRAINED) -> tuple[str, ...] | None:
    """The ASPECTS in which ``attack`` / ``setting`` differs from ``trained`` under ``execution``; None when
    the attack declares none of its flags."""
    from marlguard.generator.attacks import ATTACKS

    cls, base = ATTACKS.get_class(attack), ATTACKS.get_class(trained[0])
    if not (cls.timing or cls.ranking or cls.override_shape):
        return None
    mine = (cls.timing, cls.ranking.get(setting, ""), cls.shape(execution))
    theirs = (base.timing, base.ranking.get(trained[1], ""), base.shape(execution))
    return tuple(name for name, a, b in zip(ASPECTS, mine, theirs, strict=True) if a != b)


def label(attack: str, setting: str, rate: float | None, execution: str, trained: tuple = TRAINED) -> str:
    """"trained", "rate only", "timing only", "ranking source + override shape", ... or "undeclared";
    ``rate`` None: the attack at any rate ("trained attack" for TRAINED's)."""
    new = aspects(attack, setting, execution, trained)
    if new is None:
        return "undeclared"
    if not new:
        return "trained attack" if rate is None else "trained" if rate == trained[2] else "rate only"
    return new[0] + " only" if len(new) == 1 else " + ".join(new)


def novelty_table(env: str, execution: str, trained: tuple = TRAINED) -> list[dict]:
    """One row per registered attack x setting that plays ``env`` under ``execution``: its label and, per
    aspect, its own value where it differs from ``trained``."""
    from marlguard.generator.attacks import ATTACKS

    rows = []
    for name, cls in ATTACKS.items():
        if cls.clean or env not in cls.envs or execution not in cls.executions:
            continue
        for setting in cls.settings:
            new = aspects(name, setting, execution, trained) or ()
            values = dict(zip(ASPECTS, (cls.timing, cls.ranking.get(setting, ""), cls.shape(execution)),
                              strict=True))
            rows.append({"attack": name, "setting": setting, "new": label(name, setting, None, execution, trained),
                         **{a: values[a] if a in new else "" for a in ASPECTS}})
    return rows


def novelty_markdown(rows: list[dict], execution: str, trained: tuple = TRAINED) -> list[str]:
    """The table as markdown lines."""
    out = [f"Relative to the training attack ({trained[0]}, {trained[1]}-box, {trained[2]:.0%}), under {execution} "
           "execution; a value is shown only where it differs.", "",
           "| attack | setting | what is new | timing | ranking source | override shape |", "|---|---|---|---|---|---|"]
    out += [f"| {r['attack']} | {r['setting']} | {r['new']} | {r['timing']} | {r['ranking source']} | "
            f"{r['override shape']} |" for r in rows]
    return out
