"""`ttjax isr2 --player P`: seed 000 C's iterative sim-to-real procedure with the S2R, S2R+FT and
S2R-Oracle baselines; per iteration the player model, the checkpoints and the evaluation."""

from __future__ import annotations

import json
import sys
from pathlib import Path

HELP = "iterative sim-to-real (seed 000 C) for one player, with S2R / S2R+FT / S2R-Oracle baselines"

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "experiments" / "isr2_cpu.yaml"


def add_arguments(p):
    p.add_argument("--player", help="player (seed 000: player1 .. player5); overrides the config's")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="isr2 YAML (default: experiments/isr2_cpu.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--out", required=True, help="output folder (iter1/, iter2/, ..., baselines, isr2.json/.md)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def run(args) -> int:
    from ttjax.sysid import gpu_visible, use_cpu_cores

    if sys.argv[1:2] == ["isr2"] and gpu_visible():
        # The identification step's fits (ttjax sysid, in this process) run on the host's CPU cores,
        # one XLA CPU device per core (at most 8) as `ttjax sysid` has them, while the sim rounds and
        # the cell run on the GPU; XLA's CPU code is left unpinned (the GPU backend reads the same
        # XLA_FLAGS). Before JAX starts its backends. Without a GPU the process keeps one CPU device:
        # its training spreads over every device it sees.
        use_cpu_cores(pin_code=False)
    from ttjax import config
    from ttjax import isr2

    overrides = list(args.set) + ([f"player={args.player}"] if args.player else [])
    cfg = config.load(isr2.ISR2Config, args.config, overrides)
    import time

    t0 = time.perf_counter()
    results = isr2.run(cfg, args.out, log=lambda m: print(f"{time.perf_counter() - t0:8.1f}s {m}",
                                                         file=sys.stderr, flush=True))
    if args.json:
        from ttjax.runs import _jsonable

        print(json.dumps(_jsonable(results), indent=2))
    else:
        print(isr2.markdown(results), end="")
    return 0
