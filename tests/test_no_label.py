"""No label on the wire (issue 13): attack streams keyed by the run secret, the user-held --secret-file, neutral
default run ids, and the secret nowhere in what a run writes or says."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.execution import DEFAULT_SECRET
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.generator.rollout.secret_file import read_secret_file
from marlguard.streams.codec.frame import encode
from marlguard.streams.codec.validate import RUN_ID
from marlguard.streams.errors import UsageError
from tests.conftest import marlguard

SECRET_HEX = "5ec7e75ec7e75ec7e75ec7e75ec7e75ec7e75ec7e75ec7e75ec7e75ec7e7a1b2"  # 256 bits
SECRET = int(SECRET_HEX, 16)


@pytest.fixture(scope="module")
def team():
    return load_shipped("spread")


def fired(team, secret: int, episodes: int = 16, seed: int = 5000) -> np.ndarray:
    attack = make_attack("random", 0.5, "white")
    cfg = RolloutConfig(episodes=episodes, seed=seed, batch=episodes, secret=secret)
    return np.concatenate([b.overridden for b in rollout(team, attack, cfg)])


def public_schedule(seeds, rate: float, steps: int) -> np.ndarray:
    """When the random attack fired before issue 13: default_rng([seed, salt(name)]), recomputable from begin."""
    salt = int.from_bytes(b"random".ljust(8, b"\0"), "little")
    rngs = [np.random.default_rng([int(s), salt]) for s in seeds]
    return np.array([[rng.random() < rate for rng in rngs] for _ in range(steps)]).T


def test_when_an_attack_fires_depends_on_the_secret_not_on_the_seed_alone(team):
    lab, again, mine = fired(team, DEFAULT_SECRET), fired(team, DEFAULT_SECRET), fired(team, SECRET)
    np.testing.assert_array_equal(lab, again)  # reproducible under one secret
    assert (lab != mine).mean() > 0.3  # another secret: another schedule on the same seeds
    # the schedule a detector could compute from begin's seed before: now no better than chance
    fires_when_public_says = public_schedule(np.arange(5000, 5016), 0.5, 25)
    agreement = ((fires_when_public_says & mine) | (~fires_when_public_says & ~mine)).mean()
    assert 0.35 < agreement < 0.65


def test_neutral_default_run_ids(team):
    from marlguard.tools.lab.generate import GenerateConfig

    cfg = GenerateConfig(env="spread", attack="random", rate=0.25, setting="white", seed=1000)
    run = cfg.run_id()
    assert RUN_ID.match(run) and run.startswith("run-") and len(run) == 20
    assert not any(word in run for word in ("random", "white", "0.25", "clean", "1000"))
    assert GenerateConfig(env="spread", attack="random", rate=0.25, setting="white", seed=1000).run_id() == run
    assert GenerateConfig(env="spread", attack="random", rate=0.5, setting="white", seed=1000).run_id() != run
    assert GenerateConfig(env="spread", attack="random", rate=0.25, setting="white", seed=1000,
                          secret=SECRET).run_id() != run
    assert GenerateConfig(run="mine", attack="random").run_id() == "mine"


def test_a_key_file_reads_and_a_bad_one_is_refused_in_one_line(tmp_path):
    good = tmp_path / "run.key"
    good.write_text(SECRET_HEX + "\n")
    assert read_secret_file(good) == SECRET
    bad = {"empty": "", "not hex": "zz" * 20, "too short": "ab" * 8, "too long": "ab" * 65,
           "two lines": SECRET_HEX[:32] + "\n" + SECRET_HEX[32:], "zeros": "0" * 64}
    for what, text in bad.items():
        path = tmp_path / what.replace(" ", "_")
        path.write_text(text)
        with pytest.raises(UsageError) as err:
            read_secret_file(path)
        assert str(path) in str(err.value) and "\n" not in str(err.value), what
        assert not text or text[:12] not in str(err.value), what  # the message never repeats the content
    with pytest.raises(UsageError, match="cannot read"):
        read_secret_file(tmp_path / "absent.key")


def test_generate_refuses_a_bad_key_file_with_exit_2(tmp_path):
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    res = subprocess.run(marlguard("generate", "--episodes", "2", "--out", str(tmp_path / "d"),
                                   "--secret-file", str(bad)), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "--secret-file" in res.stderr
    assert not (tmp_path / "d").exists()


def _appearances(secret: int) -> list[bytes]:
    """How a secret could be written: its hex (either case), decimal, and raw big-endian bytes."""
    raw = secret.to_bytes(64, "big").lstrip(b"\0")
    return [f"{secret:x}".encode(), f"{secret:X}".encode(), str(secret).encode(), raw]


def _holds_secret(data: bytes) -> bool:
    return any(form in data for form in _appearances(SECRET))


def test_the_secret_is_in_no_record_dataset_manifest_or_log(team, tmp_path):
    from marlguard.detector.modelsets.training import FitConfig, fit_model_set
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    key = tmp_path / "run.key"
    key.write_text(SECRET_HEX)
    paths = {"attacked": tmp_path / "attacked", "clean": tmp_path / "clean"}
    res = subprocess.run(marlguard("--log-level", "debug", "generate", "--episodes", "12", "--attack", "random",
                                   "--rate", "0.5", "--execution", "sampled", "--secret-file", str(key),
                                   "--out", str(paths["attacked"])), capture_output=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert not _holds_secret(res.stdout + res.stderr)
    generate_dataset(GenerateConfig(episodes=12, execution="sampled", secret=SECRET, out=paths["clean"]))
    for path in paths.values():
        assert json.loads((path / "dataset.json").read_text())["execution"] == "sampled"
    ds = [read_dataset(p) for p in paths.values()]
    model_set = fit_model_set(ds, None, FitConfig(models=("online_linear",))).save(tmp_path / "set")
    for path in [*tmp_path.rglob("*")]:
        if path.is_file() and path != key:
            assert not _holds_secret(path.read_bytes()), path
    assert (model_set / "manifest.json").exists()
    # the records a live run would publish: begin says sampled, and no frame holds the secret
    batch = next(iter(rollout(team, make_attack("random", 0.5, "white"),
                              RolloutConfig(episodes=4, batch=4, execution="sampled", secret=SECRET))))
    frames = b"".join(encode(r) for r in batch.live_records())
    assert not _holds_secret(frames)
    assert {r.execution for r in batch.live_records() if type(r).__name__ == "Begin"} == {"sampled"}


def test_help_says_what_applies_without_a_key_file():
    from marlguard.tools.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.choices and "generate" in a.choices)
    for command in ("generate", "sweep", "evaluate"):
        text = " ".join(sub.choices[command].format_help().split())
        assert "--secret-file" in text and "lab secret" in text, command
