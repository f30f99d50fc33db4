"""Share of S2R-Oracle throws (seed 000 Table 9) the scripted controller hits and returns.

Usage: python experiments/bench/scripted_bench.py --episodes 256 --json [--distribution NAME]
   [--kinematics chain|mjx] [--mode servo|dynamics] [--out FILE]
Everything of the env is on (Table 4 latency, safety layer, ball impacts); not learned.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402

from envs.rally import RallyConfig, RallyEnv  # noqa: E402
from ttjax import scripted  # noqa: E402
from ttjax.cli.bench import device_name  # noqa: E402
from ttjax.runs import write_json  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--distribution", default="s2r_oracle")
    p.add_argument("--kinematics", default="chain", choices=["chain", "mjx"])
    p.add_argument("--mode", default="servo", choices=["servo", "dynamics"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    env = RallyEnv(RallyConfig(kinematics=a.kinematics, robot_mode=a.mode, ball_distribution=a.distribution))
    t0 = time.perf_counter()
    res = scripted.evaluate(env, jax.random.key(a.seed), a.episodes)
    res.update({"distribution": a.distribution, "kinematics": a.kinematics, "mode": a.mode,
                "seed": a.seed, "device": device_name(), "wall_s": time.perf_counter() - t0})
    if a.out:
        write_json(a.out, res)
    print(json.dumps(res) if a.json else
          f"scripted controller on {a.distribution}: returns {res['return_share']:.1%}, hits {res['hit_share']:.1%} "
          f"of {int(res['valid_throws'])} throws ({res['device']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
