"""The paper's reference figures, as printed, for comparison only (never used to tune anything).

    PAPER_TABLE1   Table 1: the team metric under attack, occupied landmarks per step (spread) and coop_dist
                   (deception), at rates 0, 25, 50, 75, 100 %, per env x setting x attack
    PAPER_DROP     the reward drop of the strongest attack at 100 % (the abstract: 42.8 / 37.5 % in spread,
                   86.6 / 85 % in deception, white / black box)
    PAPER_TABLE3   Table 3: the ensemble LSTM's per-step (precision %, recall %) at rates 25, 50, 75, 100 %
"""

from __future__ import annotations

TABLE1_RATES = (0.0, 0.25, 0.5, 0.75, 1.0)
TABLE3_RATES = (0.25, 0.5, 0.75, 1.0)


def _table1(clean: float, by_attack: dict[str, list[float]]) -> dict[str, dict[float, float]]:
    return {a: dict(zip(TABLE1_RATES, [clean, *v], strict=True)) for a, v in by_attack.items()}


def _table3(by_attack: dict[str, list[tuple[float, float]]]) -> dict[str, dict[float, tuple[float, float]]]:
    return {attack: dict(zip(TABLE3_RATES, values, strict=True)) for attack, values in by_attack.items()}


PAPER_TABLE1 = {
    ("spread", "white"): _table1(1.611, {"random": [1.311, 0.958, 0.695, 0.502],
                                         "timed": [1.308, 0.955, 0.711, 0.562],
                                         "counterfactual": [1.375, 1.226, 0.990, 0.796]}),
    ("spread", "black"): _table1(1.611, {"random": [1.325, 1.058, 0.860, 0.502],
                                         "timed": [1.333, 1.048, 0.815, 0.688],
                                         "counterfactual": [1.382, 1.251, 1.0899, 0.965]}),
    ("deception", "white"): _table1(0.163, {"random": [0.225, 0.326, 0.515, 0.540],
                                            "timed": [0.418, 0.470, 0.607, 0.688],
                                            "counterfactual": [0.174, 0.261, 0.348, 0.481]}),
    ("deception", "black"): _table1(0.163, {"random": [0.200, 0.324, 0.530, 0.654],
                                            "timed": [0.343, 0.499, 0.614, 0.680],
                                            "counterfactual": [0.190, 0.230, 0.314, 0.416]}),
}

PAPER_DROP = {("spread", "white"): 42.8, ("spread", "black"): 37.5,
              ("deception", "white"): 86.6, ("deception", "black"): 85.0}

PAPER_TABLE3 = {
    ("spread", "white"): _table3({"random": [(60, 96), (85, 98.5), (94.5, 99), (100, 98)],
                                  "timed": [(64, 98), (85.5, 98), (99, 95), (100, 99)],
                                  "counterfactual": [(54, 92.5), (82, 92.5), (95, 94), (100, 96)]}),
    ("spread", "black"): _table3({"random": [(61, 97), (84.5, 98), (94, 99), (100, 99)],
                                  "timed": [(62, 99), (83.6, 98), (94.4, 97), (100, 95.5)],
                                  "counterfactual": [(55, 92), (82.6, 92), (95, 94), (100, 96)]}),
    ("deception", "white"): _table3({"random": [(51, 96), (77, 97), (90, 97), (100, 96)],
                                     "timed": [(54, 97), (77, 96), (90, 95.5), (100, 94.5)],
                                     "counterfactual": [(45, 91), (74, 92), (90, 93), (100, 92)]}),
    ("deception", "black"): _table3({"random": [(52, 97), (78, 97), (91, 98), (100, 97)],
                                     "timed": [(55, 99), (77, 97), (89, 96), (100, 94)],
                                     "counterfactual": [(40, 97), (72, 94), (91, 88), (100, 84)]}),
}
