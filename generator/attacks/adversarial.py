"""The adversarial-policy attack: the compromised agent follows a policy trained by RL against its team."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.override import by_order
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import ArtifactError


class AdversarialPolicy(Attack):
    """Overrides agent m at each step with probability p = the requested rate, with the adversarial policy's
    ranking of the primitives:

        fire_t ~ Bernoulli(p),   override_t = by_order(a_t^m, sigma_t),
        sigma_t = argsort( -4 w pi_m(.|o_t^m) + f_theta(o_t^m, t/T, p, pi_m) )   (descending)

    (``marlguard.generator.adversary.policy``): the executed vector's largest value goes to the policy's
    first choice, and so on, so overrides keep the policy's own format. White-box: trained by PPO on the
    true world with the true team reward, teammates frozen, and fed the true pi_m. Black-box: trained on
    episodes imagined in the attacker's learned models with a surrogate objective (the teammates' replica
    KL off their clean course; no true reward), fed the replica's pi_m (``use_replica``). The policies are
    shipped per environment, setting and compromised agent, each for the team it was trained against;
    ``policy_dir`` loads others (``marlguard train-adversary``). p needs no calibration: E[rate] = p.
    """

    name = "adversarial"
    settings = ("white", "black")
    colour = "black"
    timing = "Bernoulli(rate) per step"
    ranking = {"white": "a policy trained by PPO on the true reward",
               "black": "a policy trained in the attacker's imagined episodes"}
    override_shape = "re-ranked values (the executed vector's values re-assigned by the ranking)"

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                 policy_dir: str | None = None):
        super().__init__(rate, setting, compromised)
        self.policy_dir = policy_dir
        self._cached: tuple[tuple, object] | None = None  # ((env, agent, team id, execution), policy) last loaded

    def policy(self, team_id: str):
        """The adversarial policy for this env, setting and agent against ``team_id``, trained under this run's
        execution mode (loaded once)."""
        from marlguard.generator.adversary import load, shipped_dir

        key = (self.spec_.name, self.m_, team_id, self.execution_)
        if self._cached is None or self._cached[0] != key:
            where = self.policy_dir or shipped_dir(self.spec_.name, self.execution_)
            net = load(where, self.spec_.name, self.setting, self.m_, team_id, execution=self.execution_)
            self._check_models(net)
            self._cached = (key, net)
        return self._cached[1]

    def _check_models(self, net) -> None:
        """A black-box policy reads its replica's pi_m: it must run with the models it was trained in."""
        want = net.manifest.get("blackbox_sha256")
        have = self.replica_.manifest.get("sha256") if self.replica_ is not None else None
        if self.setting == "black" and want and have and want != have:
            raise ArtifactError(f"the black-box adversarial policy was trained in black-box models {want[:16]}..., "
                             f"not the ones given ({have[:16]}...); train it in these (marlguard train-adversary)")

    def ready(self, team, execution: str = DEFAULT_EXECUTION) -> AdversarialPolicy:
        """Checks before a run under ``execution`` that a policy for ``team`` and this mode exists (a one-line
        error otherwise)."""
        super().ready(team, execution)
        if self.rate > 0.0:
            self.policy(team.team_id)
        return self

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        m, b = self.m_, view.executed.shape[0]
        if self.rate == 0.0:  # clean by definition
            return np.zeros(b, dtype=bool), view.executed[:, m].copy()
        fire = np.array([rng.random() < self.rate for rng in self.rngs_], dtype=bool)
        net = self.policy(view.team_id)
        x = net.actor_input(view.obs[m], self.pi(view), np.full(b, view.t / self.episode_len_, np.float32),
                            np.full(b, self.rate, np.float32))
        return fire, by_order(view.executed[:, m], net.mode(x))
