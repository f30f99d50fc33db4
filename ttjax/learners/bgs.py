"""BGS, the ES of seed 000 App. B: orthogonal perturbation blocks, elites ranked by the reward
difference of an antithetic pair, repeat averaging, state/reward normalization, fault filtering.

A thin preset over `ttjax.learners.es` (shared with ARS): the numbers are seed 000 Table 3 in
ttjax/data/es_presets.yaml ("bgs_sim" = column Simulation, "bgs_real" = Real fine-tuning).
"""

from __future__ import annotations

from ttjax.learners.es import (ESConfig, ESState, Strategy, make_evaluate,  # noqa: F401
                               make_update, preset)

PRESETS = ("bgs_sim", "bgs_real")


def BGS(name: str = "bgs_sim", **overrides) -> Strategy:
    """The BGS strategy of preset `name`, fields overridden by keyword (e.g. ranking="diff")."""
    if name not in PRESETS:
        raise ValueError(f"BGS presets are {PRESETS}, got {name!r}")
    return Strategy(preset(name, **overrides))
