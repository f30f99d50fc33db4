"""Rally env throughput at batch sizes 1k..64k on the device at hand, everything on, as JSON.

Usage (GPU, the lead): python experiments/bench/env_bench.py --json [--rollout training|open-loop]
   [--modes servo,dynamics] [--kinematics mjx,chain] [--batches 1024,...] [--steps 200] [--out FILE]
Each row is one `ttjax.cli.bench.measure_training_rollout` (the default: B BGS training episodes of
the shipped policy, compacted as they end, the env steps the live episodes took) or, with
--rollout open-loop, `measure_env` (auto-reset lax.scan of --steps policy steps of a smooth
command); latency lines, ball with impacts, safety layer, rewards, observation history; compile excluded.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from ttjax.cli.bench import device_name, measure_env, measure_training_rollout  # noqa: E402
from ttjax.runs import write_json  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", default="1024,4096,16384,65536")
    p.add_argument("--modes", default="servo,dynamics")
    p.add_argument("--kinematics", default="mjx,chain")
    p.add_argument("--steps", type=int, default=100, help="open-loop steps (the training rollout: the preset's horizon)")
    p.add_argument("--rollout", choices=["training", "open-loop"], default="training")
    p.add_argument("--policy", default="shipped", help="training rollout's policy (ttjax bench env --policy)")
    p.add_argument("--dynamics-max-batch", type=int, default=65536)
    p.add_argument("--out", default=None, help="JSON file (default experiments/bench/env_bench_<device>.json)")
    p.add_argument("--json", action="store_true", help="print the JSON to stdout")
    a = p.parse_args(argv)
    rows = []
    for mode in a.modes.split(","):
        for kin in a.kinematics.split(","):
            for b in (int(x) for x in a.batches.split(",")):
                if mode == "dynamics" and b > a.dynamics_max_batch:
                    continue
                try:
                    r = (measure_training_rollout(b, mode, kin, policy=a.policy) if a.rollout == "training"
                         else measure_env(b, a.steps, mode, kin))
                except Exception as err:  # e.g. out of memory at the largest batch: record it, go on
                    r = {"batch": b, "mode": mode, "kinematics": kin, "error": f"{type(err).__name__}: {str(err)[:200]}"}
                rows.append(r)
                print(json.dumps(r), file=sys.stderr, flush=True)
    device = device_name()
    out = {"device": device, "rows": rows}
    path = Path(a.out) if a.out else Path(__file__).with_name(
        "env_bench_" + "".join(c if c.isalnum() else "_" for c in device).strip("_") + ".json")
    write_json(path, out)
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
