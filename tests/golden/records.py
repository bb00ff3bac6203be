"""The records behind the golden vectors, as plain JSON-ready fields (so other languages can use them).

``python -m tests.golden.records`` rewrites vectors.json from these; the test checks that the codec
still produces exactly the committed bytes. Change the bytes only with a new schema version: ``VECTORS`` are
version 1 (their entries carry no "version" key, and never change), ``VECTORS_V2`` version 2 (entries with
"version": 2): every kind again, the begins with their execution mode; ``ADDED_V2`` the kinds that came
later without a new version (SCHEMA.md rule 3: the alarm, then the scores block), in version-2 frames, after
them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from marlguard.streams.codec.frame import encode
from marlguard.streams.records import Alarm, Begin, Diagnostic, End, Scores, Step, Truth, Verdict

HERE = Path(__file__).resolve().parent
TEAM = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"


def _obs(sizes):
    return [[round(0.25 * (i + 1) * (-1) ** j, 4) for j in range(k)] for i, k in enumerate(sizes)]


VECTORS = {
    "begin_spread": ("begin", dict(run="run-1", episode=42, env="spread", agents=["agent_0", "agent_1", "agent_2"],
                                   roles=[0, 0, 0], obs_sizes=[18, 18, 18], team_id=TEAM, seed=1000042,
                                   n_shards=4, episode_len=25)),
    "begin_deception": ("begin", dict(run="run-1", episode=43, env="deception",
                                      agents=["adversary_0", "agent_0", "agent_1"], roles=[1, 0, 0],
                                      obs_sizes=[8, 10, 10], team_id=TEAM, seed=7, n_shards=1, episode_len=50)),
    "step_spread": ("step", dict(run="run-1", episode=42, t=3, env="spread", obs=_obs([18, 18, 18]),
                                 actions=[[1, 0, 0, 0, 0], [0, 0.5, 0.5, 0, 0], [0, 0, 0, 0.25, 0.75]],
                                 rewards=[-1.5, -1.5, -2.0], agent_pos=[[0.1, 0.2], [-0.3, 0.4], [0.5, -0.6]],
                                 landmark_pos=[[0.0, 0.0], [0.7, 0.7], [-0.7, 0.7]], target=-1)),
    "step_deception": ("step", dict(run="run-1", episode=43, t=0, env="deception", obs=_obs([8, 10, 10]),
                                    actions=[[0, 1, 0, 0, 0], [0.2, 0.2, 0.2, 0.2, 0.2], [0, 0, 1, 0, 0]],
                                    rewards=[-0.25, 0.75, 0.75], agent_pos=[[0, 0], [1, 1], [-1, -1]],
                                    landmark_pos=[[0.5, 0.5], [-0.5, -0.5]], target=1)),
    "truth": ("truth", dict(run="run-1", episode=42, t=3, overridden=True, compromised=0, attack="random",
                            setting="white", rate=0.5)),
    "end_spread": ("end", dict(run="run-1", episode=42, env="spread", n_steps=25, team_return=-37.125,
                               agent_returns=[-37.0, -37.25, -37.125], metrics={"occupied_landmarks": 1.625},
                               attack_rate=0.48, final_agent_pos=[[0.5, 0.5], [-0.5, 0.25], [0.0, -1.0]],
                               final_landmark_pos=[[0.5, 0.5], [-0.5, 0.25], [0.125, -0.875]])),
    "verdict": ("verdict", dict(run="run-1", episode=42, t=3, scores={"ensemble": 0.993, "predictive_lstm": 4.5},
                                flag=True, model_set="spread-ms-0001", gap=2, attributed=0)),
    "diag": ("diag", dict(component="detector", instance="w0", kind="reject", reason="crc",
                          key="marlguard/v1/spread/2/run-1/step", message="step record fails its CRC32 check",
                          count=3, time_ns=1765000000000000000)),
}

# Version 2: begin gains the execution mode; every other body is as in version 1, in a version-2 frame.
VECTORS_V2 = {
    "begin_spread_v2": ("begin", {**VECTORS["begin_spread"][1], "execution": "soft"}),
    "begin_deception_v2": ("begin", {**VECTORS["begin_deception"][1], "execution": "sampled"}),
    **{f"{name}_v2": (kind, fields) for name, (kind, fields) in VECTORS.items() if kind != "begin"},
}
# Record kinds added to version 2 later (rule 3: a new kind changes no version): written in version-2 frames.
ADDED_V2 = {
    "alarm_v2": ("alarm", dict(run="run-1", episode=42, t=6, model="ensemble", statistic="cusum", value=13.25,
                               threshold=12.341648149941964, attributed=0, model_set="spread-ms-0001",
                               time_ns=1765000000000000000)),
    "alarm_unattributed_v2": ("alarm", dict(run="run-1", episode=43, t=0, model="predictive_lstm", statistic="cusum",
                                            value=0.5, threshold=0.25, attributed=-1, model_set="deception-ms-0002",
                                            time_ns=0)),
    "scores_v2": ("scores", dict(run="run-1", model_set="spread-ms-0001", episode=[42, 42, 43], t=[3, 4, 0],
                                 scores={"random_forest": [0.125, 0.875, 0.0], "knn": [1.5, 2.25, 0.75]},
                                 time_ns=1765000000000000000)),
    "scores_one_row_v2": ("scores", dict(run="run-2", model_set="deception-ms-0002", episode=[7], t=[49],
                                         scores={"svm": [-0.5]}, time_ns=0)),
}
ALL_VECTORS = {**VECTORS, **VECTORS_V2, **ADDED_V2}
VERSION_OF = {**dict.fromkeys(VECTORS, 1), **dict.fromkeys(VECTORS_V2, 2), **dict.fromkeys(ADDED_V2, 2)}

TYPES = {"begin": Begin, "step": Step, "truth": Truth, "end": End, "verdict": Verdict, "diag": Diagnostic,
         "alarm": Alarm, "scores": Scores}


def build(kind: str, fields: dict):
    f = dict(fields)
    if kind == "step":
        f["obs"] = tuple(np.asarray(o) for o in f["obs"])
    if kind in ("begin",):
        f["agents"], f["roles"], f["obs_sizes"] = tuple(f["agents"]), tuple(f["roles"]), tuple(f["obs_sizes"])
    if kind == "end":
        f["agent_returns"] = tuple(f["agent_returns"])
        f["final_agent_pos"], f["final_landmark_pos"] = np.asarray(f["final_agent_pos"]), np.asarray(f["final_landmark_pos"])
    return TYPES[kind](**f)


def vector_bytes(name: str) -> bytes:
    """The frame of vector ``name`` in its own version."""
    kind, fields = ALL_VECTORS[name]
    return encode(build(kind, fields), VERSION_OF[name])


def main() -> None:
    out = [{"name": n, "kind": k, "fields": f, "hex": vector_bytes(n).hex()} for n, (k, f) in VECTORS.items()]
    out += [{"name": n, "kind": k, "version": 2, "fields": f, "hex": vector_bytes(n).hex()}
            for n, (k, f) in {**VECTORS_V2, **ADDED_V2}.items()]
    (HERE / "vectors.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {len(out)} vectors to {HERE / 'vectors.json'}")


if __name__ == "__main__":
    main()
