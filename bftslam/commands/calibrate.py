"""``bftslam calibrate [--seeds 0 1 ... 7] [--target 0.867] [--check]``: fit the odometry alphas.

The procedure is ``simulator.calibrate``'s; this module is its command line.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from simulator.calibrate import (
    ALPHA_SHAPE,
    THESIS_DEAD_RECKONING_RMSE,
    calibrate,
    dead_reckoning_rmse,
    true_keyframes,
)
from simulator.scenario import default_scenario


def register(subparsers: Any) -> None:
    """Add the ``calibrate`` subcommand."""
    p = subparsers.add_parser(
        "calibrate",
        help="fit the odometry alphas to the thesis's dead-reckoning RMSE",
        description="Run the thesis scenario once per seed and bisect the odometry alphas "
        "(k times a fixed shape) until the mean dead-reckoning APE RMSE over the seeds matches "
        "--target; with --check, report the default alphas' RMSE per seed instead.",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=list(range(8)),
        metavar="SEED",
        help="seeds to run (default: 0 to 7)",
    )
    p.add_argument(
        "--target",
        type=float,
        default=THESIS_DEAD_RECKONING_RMSE,
        metavar="M",
        help=f"mean dead-reckoning RMSE to match, metres (default: {THESIS_DEAD_RECKONING_RMSE})",
    )
    p.add_argument("--check", action="store_true", help="evaluate the default alphas")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Calibrate, or with ``--check`` report the defaults' RMSE per seed."""
    scenario = default_scenario()
    if args.check:
        values = []
        for seed in args.seeds:
            init, truth = true_keyframes(scenario, seed)
            values.append(dead_reckoning_rmse(init, truth, scenario.odometry_alphas, seed))
            print(f"seed {seed}: dead-reckoning RMSE {values[-1]:.3f} m")
        print(f"mean {np.mean(values):.3f} m  (alphas {scenario.odometry_alphas})")
        return 0
    k, values = calibrate(scenario, args.seeds, args.target)
    alphas = tuple(float(f"{k * a:.3g}") for a in ALPHA_SHAPE)
    for seed, v in zip(args.seeds, values, strict=True):
        print(f"seed {seed}: dead-reckoning RMSE {v:.3f} m")
    print(f"k = {k:.4g}; mean RMSE {np.mean(values):.3f} m; alphas (3 s.f.) = {alphas}")
    return 0
