r"""The paper's Table I on simulated arms, with two baselines: ``softarm_ablation``.

    softarm_ablation -o ablation.md --frames 13000 --campaign-seeds 0 1 2 --seeds 0 1 2 \\
        --test-arm-seed 100

Each campaign seed ``c`` is one simulated campaign (``softarm_ik.data.dataset
.from_simulation`` with seed ``c``) on simulated arm instance ``c`` of the simulator file
(``--arm``, default the packaged arm). On each campaign every method is trained once per
training seed: the dual LSTM with each loss set of Table I (``f+i``, ``f+i+c``, ``f+c``)
under each stopping rule (``softarm_ik.learn.train.stopping_value``), a memoryless MLP
inverse, and (no seed) a constant-curvature analytic inverse. The workspace is fitted
per campaign to its training tip positions. Every model then tracks the paper's four
trajectories on the test arm instance (``--test-arm-seed``), which no model trained on.

A table cell pools the 3-D tip errors of all scored steps of all runs of its row
(campaigns x training seeds x trajectories): mean, pooled standard deviation, maximum.
Beside them the spreads: the standard deviation over campaigns (of each campaign's mean,
averaged over training seeds) and over training seeds (of each seed's mean, averaged over
campaigns).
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
from softarm_common.errors import SoftarmError
from softarm_ik.control.runtime import DualModel
from softarm_ik.control.trajectories import TRAJECTORY_NAMES, Workspace
from softarm_ik.data.campaign import MODES, CollectionConfig
from softarm_ik.data.dataset import from_simulation
from softarm_ik.data.windows import frames_from_datasets
from softarm_ik.evaluation.evaluate import evaluate
from softarm_ik.learn.baselines import ConstantCurvatureModel, MlpModel
from softarm_ik.learn.config_checks import STOPPING_RULES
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
LOOPS = ("open", "closed")


class AblationError(SoftarmError, ValueError):
    """The ablation's seeds cannot give a held-out test (or are otherwise unusable)."""


def check_seeds(campaign_seeds: Sequence[int], seeds: Sequence[int], test_arm_seed: int) -> None:
    """Refuse seed lists that would test a model on an arm it trained on, or repeat a run."""
    if not campaign_seeds or not seeds:
        raise AblationError("--campaign-seeds and --seeds each need at least one seed")
    for flag, values in (("--campaign-seeds", campaign_seeds), ("--seeds", seeds)):
        if len(set(values)) != len(values):
            raise AblationError(f"{flag} {list(values)}: a seed is repeated; give each once")
    if test_arm_seed in campaign_seeds:
        raise AblationError(
            f"--test-arm-seed {test_arm_seed} is also a campaign seed "
            f"(--campaign-seeds {list(campaign_seeds)}): the models trained on that arm "
            "instance would be tested on it; choose a test arm seed outside the campaign "
            "seeds (the default is 100)"
        )


def run_ablation(
    *,
    n_frames: int,
    seeds: Sequence[int],
    campaign_seeds: Sequence[int] = (0, 1, 2),
    test_arm_seed: int = 100,
    arm_config: SimulatorConfig | None = None,
    trajectories: Sequence[str] = TRAJECTORY_NAMES,
    n_steps: int = 40,
    fill: float = 0.6,
    loops: Sequence[str] = ("open",),
    stoppings: Sequence[str] = STOPPING_RULES,
    collection_mode: str = "duplicate",
    noise_kpa: float = CollectionConfig.noise_kpa,
    train_options: dict[str, Any] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train every method on every campaign, track on the test arm; return runs and setup."""
    check_seeds(campaign_seeds, seeds, test_arm_seed)
    arm_config = arm_config or SimulatorConfig.default()
    options = dict(train_options or {})
    base = TrainConfig(**options)
    collection = CollectionConfig(
        mode=collection_mode, noise_kpa=noise_kpa, max_pressure_kpa=arm_config.max_pressure_kpa
    )
    test_arm = {"seed": test_arm_seed, "fingerprint": arm_config.fingerprint(test_arm_seed)}
    track = {"arm_seed": test_arm_seed, "n_steps": n_steps, "fill": fill}
    campaigns: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    for campaign_seed in campaign_seeds:
        arm = arm_config.record(campaign_seed)
        dataset = from_simulation(arm_config, n_frames, seed=campaign_seed, collection=collection)
        frames = frames_from_datasets(
            [dataset], ["simulation"], arm=arm, val_fraction=base.val_fraction
        )
        workspace = Workspace.from_positions(frames.p_m[frames.usable & frames.train])
        campaigns.append(
            {
                "seed": campaign_seed,
                "fingerprint": arm["fingerprint"],
                "valid_frames": int(frames.usable.sum()),
                "collection": dataset.provenance["collection"],
                "split": frames.split,
                "workspace": workspace.to_dict(),
            }
        )
        log(f"campaign {campaign_seed} (arm {arm['fingerprint']})")

        context = {
            "workspace": workspace,
            "arm_config": arm_config,
            "trajectories": trajectories,
            "loops": loops,
            "track": track,
            "log": log,
            "run": {
                "campaign_seed": campaign_seed,
                "trained_on": arm["fingerprint"],
                "tested_on": test_arm["fingerprint"],
            },
        }
        started = time.monotonic()
        cc = ConstantCurvatureModel.fit(frames, arm)
        seconds = time.monotonic() - started
        runs += _track(cc, context, method=CC, stopping=None, seed=None, train_seconds=seconds)
        for seed in seeds:
            for stopping in stoppings:
                for losses in LOSS_SETS:
                    config = {**options, "losses": losses, "seed": seed, "stopping": stopping}
                    trained = train(
                        [dataset], ["simulation"], TrainConfig(**config), arm, log=lambda _: None
                    )
                    runs += _track(
                        DualModel(*to_arrays_meta(trained)),
                        context,
                        train_seconds=trained.metrics["train_seconds"],
                        method=losses,
                        stopping=stopping,
                        seed=seed,
                        forward_val_mm=trained.metrics["validation"]["forward_mean_mm"],
                        best_epoch=trained.metrics["best_epoch"],
                    )
            started = time.monotonic()
            mlp = MlpModel.fit(
                frames,
                arm_config.max_pressure_kpa,
                seed=seed,
                epochs=base.epochs,
                patience=base.patience,
            )
            seconds = time.monotonic() - started
            runs += _track(
                mlp, context, method=MLP, stopping=None, seed=seed, train_seconds=seconds
            )
    return {
        "setup": {
            "arm": arm_config.arm.name,
            "frames": n_frames,
            "collection_mode": collection_mode,
            "noise_kpa": noise_kpa,
            "campaigns": campaigns,
            "test_arm": test_arm,
            "seeds": list(seeds),
            "stoppings": list(stoppings),
            "loops": list(loops),
            "trajectories": list(trajectories),
            "n_steps": n_steps,
            "fill": fill,
            "training": {
                **asdict(base),
                "losses": "per row",
                "seed": "per seed",
                "stopping": "per row",
            },
        },
        "runs": runs,
    }


def _track(model: Any, context: dict[str, Any], **run: Any) -> list[dict[str, Any]]:
    """Track every trajectory with ``model`` in each loop mode: one run record per loop.

    ``context``: the campaign's workspace, the arm, the tracking options, the log and the
    fields every run of the campaign records; ``run``: this model's fields.
    """
    records = []
    run = {**context["run"], **run}
    for loop in context["loops"]:
        tracked = evaluate(
            model,
            context["workspace"],
            context["arm_config"],
            context["trajectories"],
            closed_loop=loop == "closed",
            **context["track"],
        )
        errors = np.concatenate([r.errors_mm for r in tracked])
        records.append(
            {
                **run,
                "loop": loop,
                "errors_mm": {r.trajectory: r.errors_mm.tolist() for r in tracked},
                "missing": sum(r.missing for r in tracked),
            }
        )
        label = f"{run['method']} ({run['stopping']})" if run["stopping"] else run["method"]
        context["log"](
            f"  {label:>24s} seed {run['seed']}, {loop} loop: mean {errors.mean():.2f} mm "
            f"({run['train_seconds']:.0f} s)"
        )
    return records


def _run_errors(run: dict[str, Any], trajectories: Sequence[str]) -> np.ndarray:
    return np.concatenate([run["errors_mm"][t] for t in trajectories])


def _std(values: Sequence[float]) -> float:
    """Sample standard deviation; NaN for fewer than two values (no spread to show)."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def aggregate(runs: Sequence[dict[str, Any]], trajectories: Sequence[str]) -> dict[str, Any]:
    """One row's figures from its runs (same method, stopping rule and loop).

    ``mean_mm``, ``std_mm``, ``max_mm``: over every scored step of every run pooled (the
    pooled standard deviation, not a mean of per-run ones). ``campaign_std_mm``: the
    standard deviation of the per-campaign means (each the mean over training seeds of
    that campaign's run means); ``seed_std_mm``: of the per-seed means (each averaged over
    campaigns); NaN where there is only one campaign or no training seed.
    """
    pooled = np.concatenate(
        [np.concatenate([r["errors_mm"][t] for t in trajectories]) for r in runs]
    )
    run_mean = [
        float(np.mean(np.concatenate([r["errors_mm"][t] for t in trajectories]))) for r in runs
    ]

    def spread(key: str) -> float:
        groups: dict[Any, list[float]] = {}
        for run, mean in zip(runs, run_mean, strict=True):
            groups.setdefault(run[key], []).append(mean)
        if None in groups:
            return float("nan")
        return _std([float(np.mean(means)) for means in groups.values()])

    forward = [r["forward_val_mm"] for r in runs if "forward_val_mm" in r]
    return {
        "runs": len(runs),
        "steps": len(pooled),
        "missing": int(sum(r["missing"] for r in runs)),
        "mean_mm": float(pooled.mean()),
        "std_mm": float(pooled.std()),
        "max_mm": float(pooled.max()),
        "campaign_std_mm": spread("campaign_seed"),
        "seed_std_mm": spread("seed"),
        "trajectory_mean_mm": {
            t: float(np.mean(np.concatenate([r["errors_mm"][t] for r in runs])))
            for t in trajectories
        },
        "forward_val_mm": float(np.mean(forward)) if forward else float("nan"),
        "train_seconds": float(np.mean([r["train_seconds"] for r in runs])),
    }


def _model(run: dict[str, Any]) -> tuple[Any, ...]:
    """What identifies the model a run tracked with (its loop aside)."""
    return run["method"], run["stopping"], run["campaign_seed"], run["seed"]


def worst_steps(
    members: Sequence[dict[str, Any]],
    runs: Sequence[dict[str, Any]],
    trajectories: Sequence[str],
) -> dict[str, int]:
    """Where a row's worst steps are, counted over its trajectory runs.

    ``first_worst``: runs whose first scored step is their worst (the lead-in did not
    bring the arm onto the path). For closed-loop members, ``worse_than_open``: runs whose
    worst step is above the worst step of the same model's open-loop run of the same
    trajectory, out of ``paired`` runs that have one.
    """
    opened = {_model(r): r for r in runs if r["loop"] == "open"}
    counts = {"trajectory_runs": 0, "first_worst": 0, "paired": 0, "worse_than_open": 0}
    for run in members:
        twin = opened.get(_model(run)) if run["loop"] == "closed" else None
        for name in trajectories:
            errors = run["errors_mm"][name]
            counts["trajectory_runs"] += 1
            counts["first_worst"] += bool(errors) and int(np.argmax(errors)) == 0
            if twin is not None and errors and twin["errors_mm"][name]:
                counts["paired"] += 1
                counts["worse_than_open"] += max(errors) > max(twin["errors_mm"][name])
    return counts


def rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The table's rows in order: per loop, the loss sets per stopping rule, then baselines."""
    setup = report["setup"]
    order = [(m, s) for s in setup["stoppings"] for m in LOSS_SETS] + [(CC, None), (MLP, None)]
    out = []
    for loop in setup["loops"]:
        for method, stopping in order:
            members = [
                r
                for r in report["runs"]
                if (r["method"], r["stopping"], r["loop"]) == (method, stopping, loop)
            ]
            if members:
                figures = aggregate(members, setup["trajectories"])
                figures.update(worst_steps(members, report["runs"], setup["trajectories"]))
                out.append({"method": method, "stopping": stopping, "loop": loop, **figures})
    return out


def _mm(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.2f}"


def format_table(report: dict[str, Any]) -> str:
    """The markdown report: setup lines naming every arm instance, one table per loop."""
    setup = report["setup"]
    names = setup["trajectories"]
    arms = ", ".join(
        f"seed {c['seed']} ({c['fingerprint']}; {c['valid_frames']} valid frames, {c['split']})"
        for c in setup["campaigns"]
    )
    test = setup["test_arm"]
    lines = [
        f"Arm {setup['arm']}: {len(setup['campaigns'])} simulated campaigns of "
        f"{setup['frames']} frames (collection mode {setup['collection_mode']}, noise "
        f"{setup['noise_kpa']:g} kPa), one per arm "
        f"instance: {arms}. Every model tracks on the held-out arm instance seed "
        f"{test['seed']} ({test['fingerprint']}). Training seeds {setup['seeds']}; stopping "
        f"rules {setup['stoppings']}; workspace fitted per campaign to its training tips; "
        f"{setup['n_steps']} commands per trajectory.",
        "",
        "Cells (mm): mean, pooled std and max of the 3-D tip error over all scored steps of "
        "all runs of the row; 'sd camp.' the std over campaigns of the per-campaign means, "
        "'sd seeds' the std over training seeds of the per-seed means; trajectory columns "
        "the pooled mean; 'F val.' F's mean validation error; 'train' seconds per run; "
        "'first worst' the trajectory runs whose first scored step is their worst; "
        "'above open' (closed loop) the runs whose worst step is above the same model's "
        "open-loop worst on the same trajectory.",
    ]
    table = report.get("rows") or rows(report)
    for loop in setup["loops"]:
        paired = any(r["loop"] == loop and r["paired"] for r in table)
        lines += [
            "",
            f"{loop.capitalize()} loop:",
            "",
            "| method | stopping | mean | std | max | sd camp. | sd seeds | "
            + " | ".join(names)
            + " | F val. | train (s) | first worst |"
            + (" above open |" if paired else ""),
            "|---|---|---|---|---|---|---|"
            + "---|" * len(names)
            + "---|---|---|"
            + ("---|" if paired else ""),
        ]
        for row in (r for r in table if r["loop"] == loop):
            cells = [row["method"], row["stopping"] or "-"]
            cells += [_mm(row[k]) for k in ("mean_mm", "std_mm", "max_mm")]
            cells += [_mm(row["campaign_std_mm"]), _mm(row["seed_std_mm"])]
            cells += [_mm(row["trajectory_mean_mm"][n]) for n in names]
            cells += [_mm(row["forward_val_mm"]), f"{row['train_seconds']:.0f}"]
            cells.append(f"{row['first_worst']} of {row['trajectory_runs']}")
            if paired:
                cells.append(f"{row['worse_than_open']} of {row['paired']}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


@command_main("softarm_ablation")
def main(argv: Sequence[str] | None = None) -> int:
    """``softarm_ablation``: Table I (and baselines) over campaigns, on a held-out arm."""
    parser = argparse.ArgumentParser(prog="softarm_ablation", description=__doc__.split("\n")[0])
    parser.add_argument("-o", "--output", default="ablation.md", help="markdown report")
    parser.add_argument("--json", help="also write the raw results (every run's errors) here")
    parser.add_argument("--frames", type=int, default=13_000, help="campaign length (frames)")
    parser.add_argument(
        "--campaign-seeds",
        type=int,
        nargs="+",
        default=[0, 1, 2],
        help="one campaign per seed, each on the simulated arm instance of that seed",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument(
        "--test-arm-seed",
        type=int,
        default=100,
        help="the arm instance every model tracks on (not one of the campaign seeds)",
    )
    parser.add_argument(
        "--arm", default="", help="simulator file (softarm_sim; default: the packaged arm)"
    )
    parser.add_argument(
        "--stopping",
        dest="stoppings",
        nargs="+",
        choices=STOPPING_RULES,
        default=list(STOPPING_RULES),
        help="stopping rules to train each loss set with (a row per loss set per rule)",
    )
    parser.add_argument("--loops", nargs="+", choices=LOOPS, default=["open"])
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORY_NAMES))
    parser.add_argument("--steps", type=int, default=40, help="commands per trajectory")
    parser.add_argument("--fill", type=float, default=0.6)
    parser.add_argument(
        "--collection-mode",
        choices=MODES,
        default="duplicate",
        help="how the campaign expands its 3-D draws to six channels (softarm_ik.data.campaign)",
    )
    parser.add_argument(
        "--noise-kpa",
        type=float,
        default=CollectionConfig.noise_kpa,
        help="the campaigns' zero-mean noise per channel and frame, kPa",
    )
    add_config_arguments(parser, exclude=("losses", "seed", "stopping"))  # set per run
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    check_seeds(args.campaign_seeds, args.seeds, args.test_arm_seed)
    torch.set_num_threads(args.threads)
    report = run_ablation(
        n_frames=args.frames,
        seeds=args.seeds,
        campaign_seeds=args.campaign_seeds,
        test_arm_seed=args.test_arm_seed,
        arm_config=SimulatorConfig.load(args.arm),
        trajectories=args.trajectories,
        n_steps=args.steps,
        fill=args.fill,
        loops=args.loops,
        stoppings=args.stoppings,
        collection_mode=args.collection_mode,
        noise_kpa=args.noise_kpa,
        train_options=config_options(args),
    )
    report["rows"] = rows(report)
    table = format_table(report)
    Path(args.output).write_text(table + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    print(table)
    return 0
