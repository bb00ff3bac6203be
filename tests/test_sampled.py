"""Sampled execution (generator/rollout/execution.py): one-hot draws from pi on per-agent streams keyed by the
episode seed and a run secret; truth against the clean draw; artifacts refused across modes."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.base import Attack, default_compromised
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.execution import DEFAULT_SECRET, draws, sample
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.errors import ArtifactError
from tests.conftest import marlguard

ENVS = ["spread", "deception"]
SEED = 9_100_000


@pytest.fixture(scope="module", params=ENVS)
def team(request):
    return load_shipped(request.param)


def run(team, attack=None, **cfg) -> dict:
    cfg = {"episodes": 12, "batch": 12, "seed": SEED, "execution": "sampled", **cfg}
    batches = list(rollout(team, attack, RolloutConfig(**cfg)))
    out = {k: np.concatenate([getattr(b, k) for b in batches]) for k in ("actions", "rewards", "overridden", "seeds")}
    out["obs"] = [np.concatenate([b.obs[i] for b in batches]) for i in range(len(batches[0].obs))]
    return out


def clean_draws(team, r: dict, secret: int = DEFAULT_SECRET) -> np.ndarray:
    """(E, T, N, 5): what every agent's stream draws from pi of the observations it was given."""
    e, t_len, n = r["actions"].shape[:3]
    obs = [o.reshape(e * t_len, -1) for o in r["obs"]]
    u = draws(r["seeds"], n, t_len, secret).transpose(0, 2, 1).reshape(-1, n)
    return sample(team.probs(obs), u).reshape(e, t_len, n, 5)


def is_one_hot(a: np.ndarray) -> bool:
    return bool(np.all((a == 0) | (a == 1)) and np.all(a.sum(-1) == 1))


def test_draws_follow_pi_and_never_pick_an_impossible_action():
    pi = np.broadcast_to(np.array([0.1, 0.0, 0.6, 0.3, 0.0]), (100_000, 5))
    u = draws(np.arange(20_000), 5, 1).reshape(-1)
    picked = sample(pi, u)
    assert is_one_hot(picked) and picked.dtype == np.float32
    np.testing.assert_allclose(picked.mean(0), pi[0], atol=0.006)
    assert picked[:, [1, 4]].sum() == 0


def test_streams_are_per_episode_and_agent_whatever_the_batching():
    seeds = np.arange(SEED, SEED + 10)
    whole = draws(seeds, 3, 25)
    np.testing.assert_array_equal(draws(seeds[4:7], 3, 25), whole[4:7])
    np.testing.assert_array_equal(draws(seeds, 3, 10), whole[:, :, :10])  # a longer episode extends the stream
    np.testing.assert_array_equal(draws(seeds, 2, 25), whole[:, :2])  # agent i's stream is its own
    assert np.all((whole >= 0) & (whole < 1)) and len(np.unique(whole)) == whole.size


def test_a_seeded_sampled_rollout_is_reproducible_and_one_hot(team):
    first = run(team, make_attack("random", 0.5))
    again = run(team, make_attack("random", 0.5))
    for key in ("actions", "rewards", "overridden"):
        np.testing.assert_array_equal(first[key], again[key], err_msg=key)
    assert is_one_hot(first["actions"]) and first["overridden"].any()
    soft = run(team, None, execution="soft")
    assert not is_one_hot(soft["actions"])


def test_another_secret_draws_otherwise_on_the_same_seeds(team):
    a, b = run(team), run(team, secret=DEFAULT_SECRET + 1)
    np.testing.assert_array_equal(a["obs"][0][:, 0], b["obs"][0][:, 0])  # the same initial states
    assert (a["actions"][:, 0] != b["actions"][:, 0]).any(axis=-1).mean() > 0.1
    np.testing.assert_array_equal(b["actions"], clean_draws(team, b, DEFAULT_SECRET + 1))


class ConstantTeam:
    """A team whose pi does not depend on what it observes: every difference between two runs on the same
    seeds is then a difference of draws."""

    def __init__(self, env: str):
        from marlguard.streams.envspec import env_spec

        self.env, self.team_id, self.spec = env, "constant", env_spec(env)
        self.pi = np.random.default_rng(3).dirichlet(np.ones(5), size=self.spec.n_agents)

    def policy(self, obs):
        p = np.broadcast_to(self.pi, (len(obs[0]), *self.pi.shape)).copy()
        return p, p.astype(np.float32)


@pytest.mark.parametrize("env", ENVS)
def test_clean_and_attacked_runs_share_every_teammates_draws(env):
    team = ConstantTeam(env)
    clean, attacked = run(team, None), run(team, make_attack("random", 0.6))
    m = default_compromised(team.spec)
    others = [i for i in range(team.spec.n_agents) if i != m]
    assert attacked["overridden"].mean() > 0.4
    np.testing.assert_array_equal(attacked["actions"][:, :, others], clean["actions"][:, :, others])
    same = ~attacked["overridden"]
    np.testing.assert_array_equal(attacked["actions"][same][:, m], clean["actions"][same][:, m])


def test_the_real_team_acts_alike_until_the_first_override(team):
    clean, attacked = run(team, None), run(team, make_attack("random", 0.3))
    first = np.argmax(attacked["overridden"], axis=1)  # the step of each episode's first override
    for e in np.flatnonzero(attacked["overridden"].any(axis=1)):
        np.testing.assert_array_equal(attacked["actions"][e, : first[e]], clean["actions"][e, : first[e]])


class EchoSometimes(Attack):
    """Fires at every step; proposes the clean draw itself at odd steps, the next primitive at even ones."""

    name = "echo"
    settings = ("white",)
    random = False

    def decide(self, view):
        a = view.executed[:, self.m_]
        return np.ones(len(a), bool), (a if view.t % 2 else np.roll(a, 1, axis=-1))


@pytest.mark.parametrize("attack", ["random", "timed-at-a-threshold", "planned", "echo"])
def test_truth_marks_exactly_the_steps_whose_action_differs_from_the_clean_draw(team, attack):
    if attack == "planned" and team.env != "deception":
        pytest.skip("planned plays deception only")
    made = {"echo": lambda: EchoSometimes(1.0), "timed-at-a-threshold": lambda: make_attack("timed", 0.5, threshold=0.9)}
    a = made.get(attack, lambda: make_attack(attack, 0.5))()
    r = run(team, a)
    m = a.m_
    clean = clean_draws(team, r)
    np.testing.assert_array_equal(r["overridden"], np.any(r["actions"][:, :, m] != clean[:, :, m], axis=-1))
    others = [i for i in range(team.spec.n_agents) if i != m]
    np.testing.assert_array_equal(r["actions"][:, :, others], clean[:, :, others])
    assert is_one_hot(r["actions"]) and r["overridden"].any()
    if attack == "echo":  # fired everywhere, changed only where it proposed another primitive
        assert not r["overridden"][:, 1::2].any() and r["overridden"][:, 0::2].all()


# -- artifacts of the other mode ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("mode", "other"), [("soft", "sampled"), ("sampled", "soft")])
def test_shipped_artifacts_of_each_mode_load_under_it_and_the_other_modes_are_refused(team, mode, other):
    """Each mode has its own folders (calibrations/<mode>/, blackbox_models/<mode>/<env>/,
    adversary_policies/<mode>/<env>/); a run loads its own, and an artifact of the other mode handed over
    by path is refused in one line by the mode it records."""
    from marlguard.generator.adversary import load as load_adversary
    from marlguard.generator.adversary import shipped_dir as adversary_dir
    from marlguard.generator.attacks.calibration import load_table, table_dir
    from marlguard.generator.blackbox import load as load_models
    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.blackbox import shipped_dir as models_dir

    m = make_attack("random").ready(team).m_
    assert load_table(team.env, "timed", "white", m, team.team_id, execution=mode).execution == mode
    assert load_shipped_blackbox(team.env, team.team_id, execution=mode).manifest["execution"] == mode
    load_adversary(adversary_dir(team.env, mode), team.env, "white", m, team.team_id, execution=mode)
    for load, name in ((lambda: load_table(team.env, "timed", "white", m, team.team_id, table_dir(other), mode),
                        f"{team.env}_timed_white_m{m}.json"),
                       (lambda: load_models(models_dir(team.env, other), team.team_id, execution=mode), "manifest.json"),
                       (lambda: load_adversary(adversary_dir(team.env, other), team.env, "white", m, team.team_id,
                                               execution=mode), f"white-agent{m}.pt")):
        with pytest.raises(ArtifactError, match=f"made for {other} execution, not {mode}") as err:
            load()
        assert name in str(err.value) and "\n" not in str(err.value)
    for attack in ("timed", "adversarial"):  # the attack finds its mode's artifacts before a run
        make_attack(attack, 0.5).ready(team, mode)
    with pytest.raises(ArtifactError, match=f"made for {other} execution"):  # and refuses the other's
        make_attack("adversarial", 0.5, policy_dir=str(adversary_dir(team.env, other))).ready(team, mode)


@pytest.fixture(scope="module")
def sampled_artifacts(tmp_path_factory):
    """Tiny black-box models and a white-box adversarial policy of the spread team, made under sampled
    execution (a few seconds; their quality is beside the point: these check form and refusals)."""
    from marlguard.generator.adversary import PPOConfig, train
    from marlguard.generator.adversary import save as save_adversary
    from marlguard.generator.blackbox import FitConfig, collect, fit
    from marlguard.generator.blackbox import save as save_models

    team = load_shipped("spread")
    where = tmp_path_factory.mktemp("sampled")
    data = collect(team, 300, progress=False, execution="sampled")
    save_models(fit(data, FitConfig(bc_epochs=1, transition_epochs=1), progress=False), where / "blackbox",
                {"command": "test"})
    net, _ = train(team, "white", None, PPOConfig(iterations=2, worlds=64, minibatch=512), progress=False,
                   execution="sampled")
    save_adversary(net, where / "adversary", "spread", "white", team.team_id, {"command": "test"}, "sampled")
    return team, where


def test_artifacts_made_under_sampled_execution_record_it_and_are_refused_under_soft(sampled_artifacts):
    from marlguard.generator.adversary import load as load_adversary
    from marlguard.generator.blackbox import load

    team, where = sampled_artifacts
    assert json.loads((where / "blackbox" / "manifest.json").read_text())["execution"] == "sampled"
    assert json.loads((where / "adversary" / "manifest.json").read_text())["white-agent0.pt"]["execution"] == "sampled"
    load(where / "blackbox", team.team_id, execution="sampled")
    load_adversary(where / "adversary", "spread", "white", 0, team.team_id, execution="sampled")
    with pytest.raises(ArtifactError, match=r"blackbox.manifest.json: made for sampled execution, not soft"):
        load(where / "blackbox", team.team_id, execution="soft")
    with pytest.raises(ArtifactError, match=r"white-agent0.pt: made for sampled execution, not soft"):
        load_adversary(where / "adversary", "spread", "white", 0, team.team_id, execution="soft")
    models = load(where / "blackbox", team.team_id, execution="sampled")
    with pytest.raises(ArtifactError, match="black-box models given: made for sampled"):  # handed over, not loaded
        make_attack("random", 0.5, "black").use_replica(models).ready(team, "soft")


def test_a_calibration_table_records_its_mode_and_is_refused_under_the_other(tmp_path):
    from marlguard.generator.attacks.calibration import load_table, read_table, table_dir

    team = load_shipped("spread")
    for name in ("spread_timed_white_m0.json", "manifest.json"):
        shutil.copy(table_dir("soft") / name, tmp_path / name)
    table = read_table(tmp_path / "spread_timed_white_m0.json")
    assert table.execution == "soft"  # the shipped tables predate modes
    table.execution = "sampled"
    table.save(tmp_path)
    assert json.loads((tmp_path / "manifest.json").read_text())["tables"]["spread_timed_white_m0.json"][
        "execution"] == "sampled"
    assert load_table("spread", "timed", "white", 0, team.team_id, tmp_path, "sampled").execution == "sampled"
    with pytest.raises(ArtifactError, match="spread_timed_white_m0.json: made for sampled execution, not soft"):
        load_table("spread", "timed", "white", 0, team.team_id, tmp_path, "soft")


def test_every_attack_that_has_artifacts_for_sampled_execution_conforms_under_it(sampled_artifacts):
    """The suite's sampled trials of the default selection skip where no artifact is made for the mode; with
    the ones made above the adversarial policy and the black-box setting are checked too (all but the rate:
    an override that equals the step's draw is no override, and how often a one-epoch replica's least
    preferred primitive or an untrained policy's first choice is the draw says nothing about the attack)."""
    from marlguard.generator.attacks import ATTACKS
    from marlguard.generator.attacks.checks import checks_for
    from marlguard.generator.blackbox import load

    team, where = sampled_artifacts
    replica = load(where / "blackbox", team.team_id, execution="sampled")
    trials = [checks_for(ATTACKS["adversarial"], "white", "spread", execution="sampled",
                         options={"policy_dir": str(where / "adversary")}),
              checks_for(ATTACKS["random"], "black", "spread", execution="sampled", replica=replica)]
    ran = []
    for checks in trials:
        for name, check in checks:
            if name != "rate":
                check()  # an AssertionError names what does not conform
                ran.append(name)
    assert ran.count("format") == 2 and len(ran) == 12


# -- the commands ------------------------------------------------------------------------------------------------
def test_generate_sampled_writes_the_mode_into_the_dataset_and_a_soft_artifact_is_refused(tmp_path):
    from marlguard.streams.datasets.dataset import read_dataset

    out = tmp_path / "s.parquet"
    res = subprocess.run(marlguard("generate", "--env", "spread", "--episodes", "6", "--attack", "random",
                                   "--rate", "0.5", "--execution", "sampled", "--out", str(out)),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    ds = read_dataset(out)
    assert ds.execution == "sampled" and ds.meta["execution"] == "sampled"
    assert "--execution sampled" in ds.meta["created_by"] and str(DEFAULT_SECRET) not in json.dumps(ds.meta)
    assert is_one_hot(ds.actions()) and ds.column("overridden").any()
    from marlguard.generator.adversary import shipped_dir

    soft = shipped_dir("spread", "soft")  # the shipped soft policies, handed over by path
    res = subprocess.run(marlguard("generate", "--env", "spread", "--episodes", "2", "--attack", "adversarial",
                                   "--rate", "0.5", "--execution", "sampled", "--adversary", str(soft),
                                   "--out", str(tmp_path / "t.parquet")), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "white-agent0.pt: made for soft execution, not sampled" in res.stderr
    assert not (tmp_path / "t.parquet").exists()


def test_a_dataset_that_records_no_mode_is_soft(tmp_path):
    from marlguard.streams.datasets.dataset import DatasetWriter, read_dataset

    with DatasetWriter(tmp_path / "old.parquet", "spread", "t", "demo"):
        pass
    assert read_dataset(tmp_path / "old.parquet").execution == "soft"


def test_the_sweep_runs_under_sampled_execution_and_refuses_the_soft_artifacts(tmp_path):
    from marlguard.generator.blackbox import shipped_dir
    from marlguard.tools.lab.sweep.run import SweepConfig, run_sweep

    done = run_sweep(SweepConfig(out=tmp_path / "a", env="spread", episodes=10, rates=(0.5,), execution="sampled",
                                 attacks=("random", "timed")), progress=False)
    status = {(r["attack"], r["setting"]): r["status"] for r in done.rows}
    assert set(status.values()) == {"ok"}  # the shipped sampled tables and black-box models
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["execution"] == "sampled"
    done = run_sweep(SweepConfig(out=tmp_path / "b", env="spread", episodes=10, rates=(0.5,), execution="sampled",
                                 attacks=("random",), settings=("black",), blackbox=str(shipped_dir("spread", "soft"))),
                     progress=False)
    assert [r["status"] for r in done.rows if r["setting"] == "black"] == ["setting unavailable"]


def _ok(*args: str) -> subprocess.CompletedProcess:
    res = subprocess.run(marlguard(*args), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return res


def test_a_model_set_keeps_the_mode_of_its_data_and_refuses_the_other(tmp_path):
    """Fitted on sampled episodes, a set records "sampled" and will not score soft data (nor evaluate it)."""
    train, val, soft = tmp_path / "train", tmp_path / "val", tmp_path / "soft"
    _ok("generate", "--env", "spread", "--episodes", "40", "--seed-range", "detector_train", "--execution",
        "sampled", "--out", str(train))
    _ok("generate", "--env", "spread", "--episodes", "20", "--seed-range", "detector_validation",
        "--execution", "sampled", "--out", str(val))
    _ok("generate", "--env", "spread", "--episodes", "10", "--execution", "soft", "--out", str(soft))
    models = tmp_path / "set"
    _ok("fit", "--env", "spread", "--data", str(train), "--validation", str(val), "--models", "online_linear",
        "--out", str(models))
    assert json.loads((models / "manifest.json").read_text())["execution"] == "sampled"
    res = subprocess.run(marlguard("score", str(soft), "--models", str(models), "--out", str(tmp_path / "s")),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "fitted on sampled execution, the data is soft" in res.stderr
    soft_set = str(shipped_model_set_dir("spread", "soft"))
    res = subprocess.run(marlguard("evaluate", "--env", "spread", "--episodes", "5", "--execution", "sampled",
                                   "--models", soft_set), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "fitted on soft execution" in res.stderr, res.stderr
