"""The adversarial policy's training configuration (no torch here: the command line reads its defaults)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class PPOConfig:
    """Training budget and PPO settings (defaults: what the shipped policies were trained with)."""

    iterations: int = 500  # each plays ``worlds`` episodes
    worlds: int = 512
    episode_len: int = 25
    min_rate: float = 0.1  # per-episode attack rates ~ U[min_rate, 1]
    lr: float = 1e-3
    epochs: int = 4  # passes over each iteration's steps
    minibatch: int = 2048
    clip: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy: float = 0.01
    value_coef: float = 0.5
    seed: int = 0
    objective: str = "kl"  # black-box: "kl" or "deviation" imagined (imagined_ground.py), "own-reward" played
    # in the real environment as agent m on its own reward (interactive_ground.py)

    def as_dict(self) -> dict:
        return asdict(self)
