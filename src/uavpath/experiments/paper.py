"""The paper's published results as data: Tables 2 and 3 and the claims a benchmark report tests.

Transcribed from section V-D of the I-TD3 paper (``shared/paper``): Table 2 ("Test results under
Environment I", static worlds E1–E4) and Table 3 ("Test results under Environment II", moving
obstacles E5–E8), each with DDPG, TD3, SAC and I-TD3 trained on E1 for 2000 episodes and tested
greedily for 2000 episodes per world. AR is the average episode return, LR, CR and SR the loss
(neither goal nor crash), collision and success rates in percent.

:data:`CLAIMS` quotes the sentences of the paper that :mod:`uavpath.experiments.report` puts to the test,
plus the ablations this project adds (``paper=False``).
"""

from __future__ import annotations

from dataclasses import dataclass

METRICS = ("AR", "LR", "CR", "SR")
ALGOS = ("ddpg", "td3", "sac", "itd3")  # the four algorithms of Tables 2–3, in their order
NAMES = {"ddpg": "DDPG", "td3": "TD3", "sac": "SAC", "itd3": "I-TD3"}
ENVIRONMENT_I = ("E1", "E2", "E3", "E4")
ENVIRONMENT_II = ("E5", "E6", "E7", "E8")


def _rows(rows: dict[str, tuple[float, ...]]) -> dict[str, dict[str, dict[str, float]]]:
    """``{scenario: 16 numbers}`` in the paper's column order -> ``{algo: {scenario: {metric: v}}}``."""
    table: dict[str, dict[str, dict[str, float]]] = {a: {} for a in ALGOS}
    for scenario, values in rows.items():
        assert len(values) == len(ALGOS) * len(METRICS), scenario
        for i, algo in enumerate(ALGOS):
            table[algo][scenario] = dict(zip(METRICS, values[4 * i : 4 * i + 4], strict=True))
    return table


# Each row: DDPG AR LR CR SR | TD3 AR LR CR SR | SAC AR LR CR SR | I-TD3 AR LR CR SR.
TABLE2 = _rows({
    "E1": (-20.28, 9.5, 13.9, 76.6, -10.05, 6.45, 11.75, 81.8, -10.41, 6.45, 11.45, 82.1,
           -11.89, 6.85, 10.6, 82.55),
    "E2": (-16.09, 7.4, 20.0, 72.6, -10.99, 6.4, 16.5, 77.1, -10.76, 6.45, 15.25, 78.3,
           -12.4, 6.45, 13.65, 79.9),
    "E3": (-21.1, 9.6, 17.9, 72.5, -12.38, 6.55, 20.05, 73.4, -12.03, 6.95, 16.75, 76.3,
           -13.6, 6.75, 15.9, 77.35),
    "E4": (-21.27, 9.45, 22.35, 68.2, -12.53, 6.95, 22.0, 71.05, -11.52, 6.45, 17.6, 75.95,
           -13.81, 7.0, 16.45, 76.55),
})
TABLE3 = _rows({
    "E5": (-21.16, 9.1, 15.25, 75.65, -11.02, 6.85, 15.25, 77.9, -10.67, 6.55, 13.45, 80.0,
           -11.67, 6.75, 11.85, 81.4),
    "E6": (-18.43, 7.55, 18.25, 74.2, -12.39, 7.85, 16.0, 76.15, -10.99, 6.45, 15.65, 77.9,
           -10.91, 6.75, 13.35, 79.9),
    "E7": (-16.17, 7.05, 23.55, 69.4, -13.36, 7.1, 19.85, 73.05, -12.13, 6.6, 18.55, 74.85,
           -16.24, 6.75, 14.8, 78.45),
    "E8": (-19.26, 7.35, 24.9, 67.75, -12.53, 6.65, 21.95, 71.4, -10.82, 6.65, 19.7, 73.65,
           -11.58, 6.45, 15.3, 78.25),
})
PUBLISHED = {algo: {**TABLE2[algo], **TABLE3[algo]} for algo in ALGOS}


def published(algo: str, scenario: str) -> dict[str, float] | None:
    """The paper's ``{"AR", "LR", "CR", "SR"}`` of ``algo`` on ``scenario``, or None if it has none."""
    return PUBLISHED.get(algo, {}).get(scenario)


def table_of(scenario: str) -> str | None:
    """``"Table 2"`` for E1–E4, ``"Table 3"`` for E5–E8, None for scenarios the paper did not test."""
    if scenario in ENVIRONMENT_I:
        return "Table 2"
    if scenario in ENVIRONMENT_II:
        return "Table 3"
    return None


@dataclass(frozen=True)
class Claim:
    """A statement a benchmark can test: ``quote`` is the paper's words, ``where`` their place.

    ``paper`` is False for the tests this project adds (ablations); their ``quote`` is then the
    paper's motivation for the component, not a result the paper reports.
    """

    id: str
    quote: str
    where: str
    paper: bool = True


CLAIMS: tuple[Claim, ...] = (
    Claim("highest-sr-env1",
          "We can see that the I-TD3 has the highest success rate in the four experimental "
          "environments of Environment I.",
          "V-D, Table 2"),
    Claim("sr-declines-env1",
          "The number of obstacles gradually increases from E1 to E4, and the success rate "
          "decreases in turn.",
          "V-D, Table 2"),
    Claim("smallest-drop-env1",
          "However, the success rate of the I-TD3 algorithm is the lowest (6%), while the SAC "
          "(6.15%), DDPG (8.4%) and TD3 (10.75%) are higher.",
          "V-D, Table 2: the drop in SR from E1 to E4"),
    Claim("lower-ar-env1",
          "Finally, compared with TD3 and SAC algorithms, the I-TD3 has a higher success rate, but "
          "the average reward is lower.",
          "V-D, Table 2"),
    Claim("sr-declines-env2",
          "As evident from the table, the success rate of the four algorithms shows a decline as "
          "the presence of dynamic obstacles increases.",
          "V-D, Table 3"),
    Claim("smallest-drop-env2",
          "In these four algorithms, from environment E5 to E8, with the increase of dynamic "
          "obstacles, the success rate of DDPG decreased by 7.9%, SAC decreased by 6.35%, TD3 "
          "decreased by 6.5%, while the success rate of the I-TD3 decreased by 3.25%.",
          "V-D, Table 3 (whose numbers give 81.4 − 78.25 = 3.15 for I-TD3, not 3.25)"),
    Claim("highest-sr-env2",
          "In the table, we can see that the success rate of the algorithm in this paper is much "
          "higher than that of DDPG, TD3 and SAC in the environment E5 to E8",
          "V-D, Table 3"),
    Claim("lowest-cr-env2",
          "and the collision rate is also the lowest among the four algorithms.",
          "V-D, Table 3"),
    Claim("faster-convergence",
          "Compared with DDPG, TD3 and SAC algorithms, the proposed algorithm has faster "
          "convergence speed and more stable convergence process.",
          "V-C, Fig. 9"),
    Claim("no-underestimation",
          "At the same time, the average TD3 algorithm is proposed, which avoids the "
          "underestimation of Q value",
          "VI (Conclusion); IV (mean target)"),
    Claim("no-overestimation",
          "and improves the stability of the algorithm on the basis of solving the problem of "
          "overestimation of Q value.",
          "VI (Conclusion); IV (mean target)"),
    Claim("ablation-mean-target",
          "When updating the target values, we choose the average value of Q, which makes the "
          "algorithm more stable.",
          "IV (motivation); ablation td3-mean vs td3 is ours", paper=False),
    Claim("ablation-per",
          "During network training, PER is introduced to prioritize the learning of important "
          "experiences, thereby reducing training time.",
          "IV (motivation); ablation td3-per vs td3 is ours", paper=False),
)
CLAIMS_BY_ID = {c.id: c for c in CLAIMS}
