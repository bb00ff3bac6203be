"""The adversarial policy of the compromised agent: its network, training grounds (white-box: the true world
and reward; black-box: imagined in the attacker's learned models with a surrogate objective), PPO, storage."""

from .policy import AdversaryNet, preference_of
from .ppo import PPOConfig
from .store import AdversaryLoadError, load, save, shipped_dir
from .train import train

__all__ = ["AdversaryLoadError", "AdversaryNet", "PPOConfig", "load", "preference_of", "save", "shipped_dir", "train"]
