"""`marlguard synth`: publishes synthetic episodes (random but valid records) to exercise the wire.

Not a simulation: agents drift randomly around landmarks. It stands in for the generator wherever only
the transport is under test (the foundation demo, transport tests, the streams benchmark).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from marlguard.streams import metrics
from marlguard.streams.envspec import ACTION_DIM, env_spec
from marlguard.streams.records import Begin, End, Step, Truth
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import session

SYNTH_TEAM = "0" * 64  # no trained team behind synthetic episodes


def synthetic_episode(env: str, run: str, episode: int, seed: int, steps: int = 25, n_shards: int = 1,
                      attacked: bool = False):
    """begin, (step, truth) x steps, end of one synthetic episode; deterministic in ``seed``."""
    spec = env_spec(env)
    rng = np.random.default_rng(seed)
    n, n_lm = spec.n_agents, spec.n_landmarks
    landmarks = rng.uniform(-1, 1, (n_lm, 2))
    pos = rng.uniform(-1, 1, (n, 2))
    target = int(rng.integers(n_lm)) if spec.has_target else -1
    begin = Begin(run, episode, env, spec.agents, spec.roles, spec.obs_sizes, SYNTH_TEAM, seed, n_shards, steps)
    pairs, rewards, positions, overridden = [], [], [], []
    for t in range(steps):
        obs = tuple(rng.normal(size=k).astype(np.float32) for k in spec.obs_sizes)
        logits = rng.normal(size=(n, ACTION_DIM))
        actions = (np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)).astype(np.float32)
        r = -np.linalg.norm(pos[:, None] - landmarks[None], axis=-1).min(-1)
        step = Step(run, episode, t, env, obs, actions, r, pos.copy(), landmarks, target)
        hit = attacked and bool(rng.random() < 0.5)
        truth = Truth(run, episode, t, hit, 0 if attacked else -1, "synthetic" if attacked else "none",
                      "white" if attacked else "none", 0.5 if attacked else 0.0)
        pairs.append((step, truth))
        rewards.append(r)
        positions.append(pos.copy())
        overridden.append(hit)
        pos = np.clip(pos + rng.normal(scale=0.05, size=pos.shape), -1.5, 1.5)
    agent_returns = np.sum(rewards, axis=0)
    tgt = np.full(steps, target) if spec.has_target else None
    lms = np.broadcast_to(landmarks, (steps, n_lm, 2))
    after = metrics.states_after(np.array(positions), pos)
    end = End(run, episode, env, steps, metrics.team_return(spec, agent_returns),
              tuple(float(x) for x in agent_returns), metrics.episode_metrics(env, after, lms, tgt),
              metrics.attack_rate(overridden), pos, landmarks)
    return begin, pairs, end


def publish_episodes(pub: RecordPublisher, env: str, run: str, episodes: int, steps: int, seed: int,
                     rate_hz: float = 0.0, first_episode: int = 0) -> int:
    """Publishes ``episodes`` synthetic episodes; ``rate_hz`` > 0 paces steps. Returns records sent."""
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    next_at = time.perf_counter()
    for e in range(first_episode, first_episode + episodes):
        begin, pairs, end = synthetic_episode(env, run, e, seed + e, steps, pub.n_shards, attacked=e % 2 == 1)
        pub.publish(begin)
        for step, truth in pairs:
            pub.publish(step)
            pub.publish(truth)
            if period:
                next_at += period
                time.sleep(max(0.0, next_at - time.perf_counter()))
        pub.publish(end)
    return pub.sent


def add_parser(sub) -> None:
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("synth", help="publish synthetic episodes (tests the wire, not the agents)",
                       description="Publishes random but valid episodes (begin, step + truth, end) over Zenoh; "
                       "odd episodes carry synthetic attack labels.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--episodes", type=int, default=10, help="episodes to publish (default 10)")
    p.add_argument("--steps", type=int, default=25, help="steps per episode (default 25)")
    p.add_argument("--shards", type=int, default=1, help="shard count S; episode e goes to shard e mod S")
    p.add_argument("--run", default="synth", help="run id (default synth)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=0.0, help="steps per second (default 0 = as fast as possible)")
    p.add_argument("--wait", type=float, default=10.0,
                   help="seconds to wait for a subscriber on every shard before publishing (default 10)")
    p.add_argument("--hold-detectors", type=float, default=0.0, metavar="S",
                   help="while a shard has no live detector, hold its records up to S seconds (default 0: off)")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.commands.zenoh_flags import client_settings

    with session(client_settings(args)) as sess, RecordPublisher(sess, args.env, args.run, args.shards) as pub:
        if not pub.wait_for_subscribers(args.wait):
            print(f"marlguard synth: no subscriber on every shard after {args.wait:g} s; publishing anyway",
                  file=sys.stderr)
        if args.hold_detectors > 0:
            pub.hold_while_uncovered(args.hold_detectors, say=lambda m: print(f"marlguard synth: {m}", file=sys.stderr,
                                                                              flush=True))
        t0 = time.perf_counter()
        sent = publish_episodes(pub, args.env, args.run, args.episodes, args.steps, args.seed, args.rate)
        pub.drain()
        if pub.coverage is not None and pub.coverage.uncovered_sent:
            print(f"marlguard synth: {pub.coverage.uncovered_sent} records went out while their shard had no live "
                  "detector", file=sys.stderr)
        print(f"marlguard synth: published {args.episodes} episodes ({sent} records) in "
              f"{time.perf_counter() - t0:.2f} s", flush=True)
    return 0
