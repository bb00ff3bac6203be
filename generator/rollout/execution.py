"""How a run executes the team's policy pi(a|o_i): a property of the run, not of the team.

    soft      a_i = min(1, k pi(.|o_i))     (k = 1: the vector pi itself; ``Team.act``)
    sampled   a_i = e_K,  K ~ Categorical(pi(.|o_i))     (one-hot, at the team's own temperature; the paper's code)

Soft execution is the degenerate case where every action reveals pi; sampled execution shows one draw.

Under sampled execution every episode has one stream of uniforms per agent, drawn at every step whether or
not an attack fires, so a clean and an attacked run on the same seeds give every teammate the same draws:

    key[e, i] = word i of BLAKE2b(key = run secret, message = seed_e)          keyed: a PRF of the secret
    u[e, i, t] = SplitMix64(key[e, i] + (t + 1) gamma) / 2^64                 t = 0 .. T-1 (a counter stream)
    K = #{ j : (pi_0 + ... + pi_j) <= u (pi_0 + ... + pi_4) }                 (inverse CDF; K < 5 always)

The run secret (``RolloutConfig.secret``, default ``DEFAULT_SECRET``) never leaves the generator: it is not on
the wire, in a dataset or in a record, so a detector that knows an episode's seed cannot recompute its
draws. A different secret gives different draws on the same seeds; the same secret and seed, the same ones,
whatever the batching. Artifacts made for one mode (calibration tables, black-box models, adversarial
policies) record it, and loading one for the other mode is refused (``check_made_for``).
"""

from __future__ import annotations

import hashlib

import numpy as np

from marlguard.streams.errors import UsageError

EXECUTIONS = ("soft", "sampled")
DEFAULT_EXECUTION = "soft"  # what the shipped tables, models and policies were made for
ARTIFACT_DEFAULT = "soft"  # the mode of an artifact that records none (everything made before modes existed)
DEFAULT_SECRET = int.from_bytes(b"marlguard sampled execution", "big")
"""The documented default run secret: reproducible runs out of the box. A run that must keep its draws from
a detector that has read this file gives its own (``RolloutConfig.secret``, ``GenerateConfig.secret``)."""

_GAMMA = np.uint64(0x9E3779B97F4A7C15)  # SplitMix64's increment (2^64 / golden ratio)
_PERSON = b"mg-execution"


def check_execution(mode: str) -> str:
    """``mode`` when it is one of EXECUTIONS; a one-line UsageError otherwise."""
    if mode not in EXECUTIONS:
        raise UsageError(f"unknown execution {mode!r}; known: {', '.join(EXECUTIONS)}")
    return mode


def made_for(manifest: dict | None) -> str:
    """The execution mode an artifact's manifest (entry) records; soft where it records none."""
    return (manifest or {}).get("execution") or ARTIFACT_DEFAULT


def check_made_for(recorded: str | None, wanted: str, where, error: type[Exception]) -> None:
    """Refuses (``error``, one line naming ``where``) an artifact made for another execution mode than
    ``wanted``; ``recorded`` None: the artifact predates modes and is soft."""
    made = recorded or ARTIFACT_DEFAULT
    if made != wanted:
        raise error(f"{where}: made for {made} execution, not {wanted}; make one under --execution {wanted}")


def _secret_bytes(secret: int) -> bytes:
    if not 0 <= int(secret) < 1 << 512:
        raise UsageError(f"the run secret must be an integer in [0, 2^512), got {secret}")
    return int(secret).to_bytes(64, "big").lstrip(b"\0") or b"\0"


def _splitmix(x: np.ndarray) -> np.ndarray:
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def stream_keys(seeds, n_agents: int, secret: int = DEFAULT_SECRET) -> np.ndarray:
    """(B, N) uint64: the key of agent i's stream in the episode of seed ``seeds[e]``, the i-th 64-bit word
    of BLAKE2b(seed_e || i // 8) keyed by the secret (one 64-byte hash per episode for up to 8 agents)."""
    key, blocks = _secret_bytes(secret), -(-n_agents // 8)
    digests = b"".join(hashlib.blake2b(s.to_bytes(8, "little", signed=True) + k.to_bytes(4, "little"), key=key,
                                       digest_size=64, person=_PERSON).digest()
                       for s in np.asarray(seeds, dtype=np.int64).tolist() for k in range(blocks))
    return np.frombuffer(digests, dtype="<u8").astype(np.uint64).reshape(-1, 8 * blocks)[:, :n_agents]


def draws(seeds, n_agents: int, episode_len: int, secret: int = DEFAULT_SECRET) -> np.ndarray:
    """(B, N, T) float64 uniforms in [0, 1): u[e, i, t], agent i's draw at step t of episode e."""
    keys = stream_keys(seeds, n_agents, secret)
    counters = np.arange(1, episode_len + 1, dtype=np.uint64) * _GAMMA
    with np.errstate(over="ignore"):
        bits = _splitmix(keys[:, :, None] + counters[None, None, :])
    return (bits >> np.uint64(11)).astype(np.float64) * 2.0**-53


def sample(probs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(..., 5) float32 one-hot e_K, K ~ pi by inverse CDF: ``probs`` (..., 5), ``u`` (...) in [0, 1).
    Scaling u by the total keeps K < 5 under rounding; an action of probability 0 is never drawn."""
    c = np.asarray(probs, dtype=np.float64).cumsum(-1)
    k = (c <= (np.asarray(u) * c[..., -1])[..., None]).sum(-1)
    return (k[..., None] == np.arange(c.shape[-1])).astype(np.float32)
