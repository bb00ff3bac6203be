"""How a run executes the team's policy pi(a|o_i): a property of the run, not of the team.

    soft      a_i = min(1, k pi(.|o_i))     (k = 1: the vector pi itself; ``Team.act``)
    sampled   a_i = e_K,  K ~ Categorical(pi(.|o_i))     (one-hot, at the team's own temperature; the paper's code)

Soft execution is the degenerate case where every action reveals pi; sampled execution shows one draw.

Under sampled execution every episode has one stream of uniforms per agent, drawn at every step whether or
not an attack fires, so a clean and an attacked run on the same seeds give every teammate the same draws:

    key[e, i] = word i of BLAKE2b(key = run secret, message = seed_e)          keyed: a PRF of the secret
    u[e, i, t] = SplitMix64(key[e, i] + (t + 1) gamma) / 2^64                 t = 0 .. T-1 (a counter stream)
    K = #{ j : (pi_0 + ... + pi_j) <= u (pi_0 + ... + pi_4) }                 (inverse CDF; K < 5 always)

Every other random stream of an episode (the attack's firing schedule and draws) comes from the same keyed
derivation, :func:`keyed_words`, under its own purpose: the attack's generator is seeded with
``keyed_words(seeds, ATTACK_PURPOSE, 4, secret, attack name)``. The run secret (``RolloutConfig.secret``,
default ``DEFAULT_SECRET``; a user's own from ``--secret-file``, ``secret_file.py``) never leaves the
generator: it is not on the wire, in a dataset, a manifest or a record, so a detector that knows an
episode's seed (begin carries it: it reproduces the environment's reset) cannot recompute its draws or when
its attack fires. A different secret gives different draws on the same seeds; the same secret and seed, the
same ones, whatever the batching. Artifacts made for one mode (calibration tables, black-box models, adversarial
policies) record it, and loading one for the other mode is refused (``check_made_for``).
"""

from __future__ import annotations

import hashlib

import numpy as np

from marlguard.streams.errors import UsageError

EXECUTIONS = ("soft", "sampled")
DEFAULT_EXECUTION = "sampled"  # the paper's threat model; every shipped artifact exists for both modes
ARTIFACT_DEFAULT = "soft"  # the mode of an artifact that records none (everything made before modes existed)
DEFAULT_SECRET = int.from_bytes(b"marlguard sampled execution", "big")
"""The documented default run secret: reproducible runs out of the box. A run that must keep its draws from
a detector that has read this file gives its own (``--secret-file``, ``secret_file.py``; in code
``RolloutConfig.secret``, ``GenerateConfig.secret``)."""

_GAMMA = np.uint64(0x9E3779B97F4A7C15)  # SplitMix64's increment (2^64 / golden ratio)
EXECUTION_PURPOSE = b"mg-execution"  # the execution draws' streams
ATTACK_PURPOSE = b"mg-attack"  # an attack's per-episode generator (its firing schedule and draws)
RUN_ID_PURPOSE = b"mg-run-id"  # the neutral default run id (tools/lab/generate.py)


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


def keyed_words(seeds, purpose: bytes, n_words: int, secret: int = DEFAULT_SECRET, salt: bytes = b"") -> np.ndarray:
    """(B, n_words) uint64: the first ``n_words`` 64-bit words of BLAKE2b(seed_e || salt || k), k = 0, 1, ...
    (4 bytes each, one 64-byte digest per 8 words), keyed by the run secret, personalised by ``purpose``
    (<= 16 bytes). The one keyed derivation of the generator: a PRF of the secret, so the words of an
    episode are unpredictable from its seed without the secret, and independent across purposes and salts.
    """
    key, blocks = _secret_bytes(secret), -(-n_words // 8)
    digests = b"".join(hashlib.blake2b(s.to_bytes(8, "little", signed=True) + salt + k.to_bytes(4, "little"),
                                       key=key, digest_size=64, person=purpose).digest()
                       for s in np.asarray(seeds, dtype=np.int64).tolist() for k in range(blocks))
    return np.frombuffer(digests, dtype="<u8").astype(np.uint64).reshape(-1, 8 * blocks)[:, :n_words]


def stream_keys(seeds, n_agents: int, secret: int = DEFAULT_SECRET) -> np.ndarray:
    """(B, N) uint64: the key of agent i's stream in the episode of seed ``seeds[e]``, word i of
    :func:`keyed_words` for the execution purpose."""
    return keyed_words(seeds, EXECUTION_PURPOSE, n_agents, secret)


def episode_generators(seeds, name: str, secret: int = DEFAULT_SECRET) -> list[np.random.Generator]:
    """One numpy generator per episode for the stream called ``name`` (an attack's name), seeded by 256 bits
    of :func:`keyed_words` (attack purpose, salt = the name): results never depend on batching, and without
    the secret the seed says nothing about them."""
    words = keyed_words(seeds, ATTACK_PURPOSE, 4, secret, name.encode("utf-8"))
    return [np.random.default_rng([int(w) for w in row]) for row in words]


def neutral_run_id(first_seed: int, description: str, secret: int = DEFAULT_SECRET) -> str:
    """``run-`` and 16 hex digits of :func:`keyed_words` (run-id purpose) of the run's first seed and
    ``description`` (every setting of the run, so two runs differ): the same run under the same secret gets
    the same id, and the id names no attack, setting or rate. Under the lab secret anyone who guesses the
    description can recompute it, as they can every stream of such a run; under a user's secret, nobody."""
    word = keyed_words([first_seed], RUN_ID_PURPOSE, 1, secret, description.encode("utf-8"))[0, 0]
    return f"run-{int(word):016x}"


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
