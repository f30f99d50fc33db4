"""Spin distributions for the player throws, from DeepMind's recorded ball states (issue 33).

The seed's player models (Table 1 / Table 9) give no spin. Where nothing better exists, a throw's
spin is drawn from the w_vel of the recorded DeepMind ball states that come to the robot
(vel_y < 0): serves.json and rallies.json (`data/real/deepmind_ball_states/`, CC-BY 4.0,
Copyright 2025 Google LLC; data/README.md). The states are in the project's world frame, so a
ball moving toward the robot (-y) with w_x > 0 carries topspin.

What is stored per data set, in ttjax/data/spin_tables.yaml (read by ttjax.samplers, which never
reads the recordings):
- per component (x, y, z) the empirical quantiles at `LEVELS` (min and max at 0 and 1);
- the correlation matrix of the components' normal scores (Gaussian copula), so the draws keep
  the recorded dependence between the components (w_y and w_z correlate at ~0.35) while each
  component's marginal is the recorded one.
A draw: z ~ N(0, R), u = Phi(z), w_i = Q_i(u_i) (piecewise linear between the stored quantiles).

    .venv/bin/python experiments/human_models/spin_from_deepmind.py [--data data/real/deepmind_ball_states]
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import numpy as np
import yaml
from scipy import stats

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "ttjax" / "data" / "spin_tables.yaml"
LEVELS = [0.0, 0.005, 0.01, 0.025, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65,
          0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 0.975, 0.99, 0.995, 1.0]
SETS = {"deepmind_serves": "serves.json", "deepmind_rallies": "rallies.json"}


def incoming_spins(path: Path) -> np.ndarray:
    rows = json.loads(path.read_text())
    if isinstance(rows, dict):
        rows = next(v for v in rows.values() if isinstance(v, list))
    a = np.array([[r["vel_y"], r["w_vel_x"], r["w_vel_y"], r["w_vel_z"]] for r in rows], float)
    a = a[np.isfinite(a).all(1) & (a[:, 0] < 0)]
    return a[:, 1:]


def summary(w: np.ndarray) -> dict:
    q = np.quantile(w, LEVELS, axis=0)                            # (L, 3)
    ranks = stats.rankdata(w, axis=0) / (len(w) + 1)
    corr = np.corrcoef(stats.norm.ppf(ranks).T)
    return {
        "n_states": int(len(w)),
        "mean_radps": [round(float(x), 2) for x in w.mean(0)],
        "std_radps": [round(float(x), 2) for x in w.std(0)],
        "quantiles_radps": {c: [round(float(x), 3) for x in q[:, i]] for i, c in enumerate("xyz")},
        "normal_score_correlation": [[round(float(x), 4) for x in row] for row in corr],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO / "data" / "real" / "deepmind_ball_states"),
                    help="folder with serves.json and rallies.json (falls back to ../shared/data/... if absent)")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    data = Path(a.data)
    if not data.is_dir():
        data = REPO.parent / "shared" / "data" / "real" / "deepmind_ball_states"
    dists = {name: summary(incoming_spins(data / f)) for name, f in SETS.items()}
    doc = {
        "_doc": ("Spin distributions (rad/s, world frame: x across, y toward the opponent, z up) that the throw "
                 "samplers (ttjax.samplers) give the player throws. The spin is drawn from DeepMind's recorded "
                 "ball states, not measured from the player: the seed's player models (Table 1 / Table 9) give "
                 "no spin, and nothing better exists for them."),
        "source": ("Google DeepMind, google-deepmind/competitive_robot_table_tennis (D'Ambrosio et al., 'Achieving "
                   "Human Level Competitive Robot Table Tennis', ICRA 2025): data/real/deepmind_ball_states/"
                   "serves.json and rallies.json, w_vel_x/y/z of the states with vel_y < 0 (coming to the robot)"),
        "license": "CC-BY 4.0 (https://creativecommons.org/licenses/by/4.0/legalcode), Copyright 2025 Google LLC",
        "how": ("per component the empirical quantiles at `levels`; the correlation of the components' normal "
                "scores (Gaussian copula). A draw: z ~ N(0, R), u = Phi(z), w_i = Q_i(u_i), Q_i piecewise linear "
                "between the quantiles."),
        "computed_by": "experiments/human_models/spin_from_deepmind.py",
        "date": datetime.date.today().isoformat(),
        "levels": LEVELS,
        "distributions": dists,
    }
    out = Path(a.out)
    header = "# Written by experiments/human_models/spin_from_deepmind.py; do not edit by hand.\n"
    out.write_text(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=140))
    for name, d in dists.items():
        print(f"{name}: {d['n_states']} states, mean {d['mean_radps']} rad/s, std {d['std_radps']} rad/s")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
