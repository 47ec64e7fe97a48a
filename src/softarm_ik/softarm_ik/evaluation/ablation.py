"""The paper's Table I on the simulated arm, with two baselines: ``softarm_ablation``.

    softarm_ablation -o ablation.md --frames 13000 --seeds 0 1 2

One simulated campaign (``softarm_ik.data.dataset.from_simulation``) is the data for every
method; one workspace fitted to its training tip positions and the paper's four
trajectories are the test for every method. Methods: the dual LSTM trained with each
loss set of Table I (``f+i``, ``f+i+c``, ``f+c``), a constant-curvature analytic
inverse fitted to the same frames, and a memoryless MLP inverse. Each learned method
is trained once per seed; the table gives the mean over seeds and, after the ``±``,
the standard deviation over seeds. The constant-curvature fit has no seed.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from softarm_common.cli import command_main
from softarm_ik.control.runtime import DualModel
from softarm_ik.control.trajectories import TRAJECTORY_NAMES, Workspace
from softarm_ik.data.campaign import MODES, CollectionConfig
from softarm_ik.data.dataset import from_simulation
from softarm_ik.data.windows import frames_from_datasets
from softarm_ik.evaluation.evaluate import evaluate, summarize
from softarm_ik.learn.baselines import ConstantCurvatureModel, MlpModel
from softarm_ik.learn.losses import LOSS_SETS
from softarm_ik.learn.train import (
    TrainConfig,
    add_config_arguments,
    config_options,
    to_arrays_meta,
    train,
)
from softarm_sim import SimulatorConfig

CC = "constant curvature"
MLP = "memoryless MLP"
METHODS = (*LOSS_SETS, CC, MLP)


def run_ablation(
    *,
    n_frames: int,
    seeds: Sequence[int],
    data_seed: int = 0,
    arm_config: SimulatorConfig | None = None,
    trajectories: Sequence[str] = TRAJECTORY_NAMES,
    n_steps: int = 40,
    fill: float = 0.6,
    closed_loop: bool = False,
    collection_mode: str = "duplicate",
    train_options: dict[str, Any] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train and track every method; return the per-seed summaries and the setup."""
    arm_config = arm_config or SimulatorConfig.default()
    arm = arm_config.record(data_seed)
    options = dict(train_options or {})
    base = TrainConfig(**options)
    collection = CollectionConfig(
        mode=collection_mode, max_pressure_kpa=arm_config.max_pressure_kpa
    )
    dataset = from_simulation(arm_config, n_frames, seed=data_seed, collection=collection)
    frames = frames_from_datasets(
        [dataset], ["simulation"], arm=arm, val_fraction=base.val_fraction
    )
    workspace = Workspace.from_positions(frames.p_m[frames.usable & frames.train])
    track = {
        "trajectories": trajectories,
        "arm_seed": data_seed,
        "n_steps": n_steps,
        "fill": fill,
        "closed_loop": closed_loop,
    }
    results: dict[str, list[dict[str, Any]]] = {method: [] for method in METHODS}

    def score(method: str, model: Any, seconds: float, extra: dict[str, Any]) -> None:
        summary = summarize(evaluate(model, workspace, arm_config, **track))
        summary.update(train_seconds=seconds, **extra)
        results[method].append(summary)
        log(f"{method:>20s}: mean {summary['overall']['mean_mm']:.2f} mm ({seconds:.0f} s)")

    started = time.monotonic()
    score(CC, ConstantCurvatureModel.fit(frames, arm), time.monotonic() - started, {})
    for seed in seeds:
        log(f"seed {seed}")
        for losses in LOSS_SETS:
            trained = train(
                [dataset],
                ["simulation"],
                TrainConfig(**{**options, "losses": losses, "seed": seed}),
                arm,
                log=lambda _: None,
            )
            validation = trained.metrics["validation"]
            score(
                losses,
                DualModel(*to_arrays_meta(trained)),
                trained.metrics["train_seconds"],
                {
                    "forward_val_mm": validation["forward_mean_mm"],
                    "best_epoch": trained.metrics["best_epoch"],
                },
            )
        started = time.monotonic()
        mlp = MlpModel.fit(
            frames,
            arm_config.max_pressure_kpa,
            seed=seed,
            epochs=base.epochs,
            patience=base.patience,
        )
        score(MLP, mlp, time.monotonic() - started, {})
    return {
        "setup": {
            "frames": n_frames,
            "collection_mode": collection_mode,
            "valid_frames": int(frames.usable.sum()),
            "split": frames.split,
            "data_seed": data_seed,
            "seeds": list(seeds),
            "arm_fingerprint": arm["fingerprint"],
            "training": {**asdict(base), "losses": "per row", "seed": "per seed"},
            **{k: (list(v) if k == "trajectories" else v) for k, v in track.items()},
        },
        "results": results,
    }


def _spread(values: Sequence[float]) -> str:
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{values.mean():.2f} ± {values.std(ddof=1):.2f}"


def format_table(report: dict[str, Any]) -> str:
    """The markdown report: setup line and one row per method."""
    setup = report["setup"]
    names = setup["trajectories"]
    lines = [
        f"Simulated campaign of {setup['frames']} frames ({setup['valid_frames']} valid; "
        f"collection mode {setup['collection_mode']}; "
        f"{setup['split']}), arm {setup['arm_fingerprint']}; seeds {setup['seeds']}; "
        f"{setup['n_steps']} commands per trajectory, "
        f"{'closed' if setup['closed_loop'] else 'open'} loop. Cells: mean over seeds ± "
        "standard deviation over seeds, of the 3-D tip error over all scored steps (mm).",
        "",
        "| method | mean (mm) | std (mm) | max (mm) | "
        + " | ".join(f"{n} mean" for n in names)
        + " | F val (mm) | train (s) |",
        "|---|---|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for method, runs in report["results"].items():
        if not runs:
            continue
        overall = [run["overall"] for run in runs]
        cells = [_spread([o[key] for o in overall]) for key in ("mean_mm", "std_mm", "max_mm")]
        for k in range(len(names)):
            cells.append(_spread([run["trajectories"][k]["mean_mm"] for run in runs]))
        forward = [run["forward_val_mm"] for run in runs if "forward_val_mm" in run]
        cells.append(_spread(forward) if forward else "-")
        cells.append(f"{np.mean([run['train_seconds'] for run in runs]):.0f}")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@command_main("softarm_ablation")
def main(argv: Sequence[str] | None = None) -> int:
    """``softarm_ablation``: Table I (and baselines) on one simulated campaign."""
    parser = argparse.ArgumentParser(prog="softarm_ablation", description=__doc__.split("\n")[0])
    parser.add_argument("-o", "--output", default="ablation.md", help="markdown report")
    parser.add_argument("--json", help="also write the raw results as JSON here")
    parser.add_argument("--frames", type=int, default=13_000, help="campaign length (frames)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--data-seed", type=int, default=0, help="campaign and arm seed")
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORY_NAMES))
    parser.add_argument("--steps", type=int, default=40, help="commands per trajectory")
    parser.add_argument("--fill", type=float, default=0.6)
    parser.add_argument("--closed-loop", action="store_true")
    parser.add_argument(
        "--collection-mode",
        choices=MODES,
        default="duplicate",
        help="how the campaign expands its 3-D draws to six channels (softarm_ik.data.campaign)",
    )
    add_config_arguments(parser, exclude=("losses", "seed"))  # each run sets both
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    report = run_ablation(
        n_frames=args.frames,
        seeds=args.seeds,
        data_seed=args.data_seed,
        trajectories=args.trajectories,
        n_steps=args.steps,
        fill=args.fill,
        closed_loop=args.closed_loop,
        collection_mode=args.collection_mode,
        train_options=config_options(args),
    )
    table = format_table(report)
    Path(args.output).write_text(table + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    print(table)
    return 0
