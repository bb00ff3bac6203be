"""The black-box attacker's models: reconnaissance, behavioural-cloning replicas, a transition model.

The attacker sees only observations and executed actions. ``collect`` records reconnaissance episodes,
``fit`` trains the models, ``save``/``load`` keep them with the team id they were made for, and
``BlackBoxModels`` answers an attack's ``probs`` and ``counterfactual_kl`` at attack time.
"""

from marlguard.generator.blackbox.actions import ActionCodec
from marlguard.generator.blackbox.fit import FitConfig, fit
from marlguard.generator.blackbox.recon import ReconData, collect
from marlguard.generator.blackbox.replica import BlackBoxModels
from marlguard.generator.blackbox.store import (
           BlackBoxLoadError,
           load,
           load_for_team,
           load_shipped_blackbox,
           save,
           shipped_dir,
)

__all__ = ["ActionCodec", "BlackBoxLoadError", "BlackBoxModels", "FitConfig", "ReconData", "collect", "fit", "load",
           "load_for_team", "load_shipped_blackbox", "save", "shipped_dir"]
