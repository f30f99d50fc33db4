"""ARS V2-t (Mania et al. 2018), the baseline seed 000 App. B compares BGS against: i.i.d.
Gaussian directions, top-b by max(R+, R-), step over the std of the 2b rewards used.

A thin preset over `ttjax.learners.es` (shared with BGS); numbers in ttjax/data/es_presets.yaml.
"""

from __future__ import annotations

from ttjax.learners.es import (ESConfig, ESState, Strategy, make_evaluate,  # noqa: F401
                               make_update, preset)


def ARS(**overrides) -> Strategy:
    """The ARS V2-t strategy, fields overridden by keyword (e.g. n_directions=8)."""
    return Strategy(preset("ars", **overrides))
