"""A guard for black-box tests: the real team, whose policy may not be used while an attack decides."""

from __future__ import annotations


class GuardedTeam:
    """The real team; any call of its policy (``probs``, ``act``, ``policy``) while ``deciding`` is an error
    naming ``who`` made it."""

    def __init__(self, team, who: str = "the black-box attack"):
        self._team, self._who, self.deciding = team, who, False

    def __getattr__(self, name):
        attr = getattr(self._team, name)
        if name in ("probs", "act", "policy") and callable(attr):
            def guarded(*args, **kwargs):
                if self.deciding:
                    raise AssertionError(f"{self._who} called the true team's {name}")
                return attr(*args, **kwargs)
            return guarded
        return attr
