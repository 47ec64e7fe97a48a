"""Train the dual LSTM (F and G together) and write one model file: ``softarm_train``.

    softarm_train bags/campaign_1 data/extra.npz -o models/arm.npz --losses f+c

Inputs are datasets (``.npz`` from ``softarm_ik.data.dataset``) or bag directories (read
with ``softarm_ik.data.dataset.from_bags``). ``train`` reads top to bottom: check and split
the frames, fit the normalization, build F and G, then epochs of shuffled batches of
training windows with validation after each epoch, early stopping on a validation
figure (``stopping_value``: the loss set's own loss, or F mm + F(G) mm for every loss
set), and the best epoch's weights kept (``select_epoch``). The output is one ``.npz`` model file
(``softarm_ik.control.modelfile``) and a PNG of the training curves beside it.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import softarm_ik.data.dataset as dataset_io
from softarm_common.arm import check_same_arm, description_of, load_arm
from softarm_common.cli import command_main
from softarm_common.errors import ConfigError
from softarm_ik.control import hysteresis
from softarm_ik.control.modelfile import (
    Normalization,
    normalization_from_meta,
    normalization_to_meta,
    read_model_file,
    write_model_file,
)
from softarm_ik.control.posture import BaseReference
from softarm_ik.control.span import PressureSpan, min_spread_kpa
from softarm_ik.control.trajectories import Workspace
from softarm_ik.data.checks import check_output
from softarm_ik.data.dataset import Dataset, DatasetError
from softarm_ik.data.windows import Frames, frames_from_datasets, window_targets, z_statistics
from softarm_ik.learn.config_checks import STOPPING_RULES, check_config, check_threads
from softarm_ik.learn.losses import LOSS_SETS, loss_terms, rollout
from softarm_ik.learn.models import (
    ForwardModel,
    InverseModel,
    load_state_arrays,
    set_statistics,
    state_arrays,
)

#: F's play operators by default (kPa): a geometric spread over the valves' range,
#: chosen before any arm was looked at and not fitted to one.
PLAY_RADII_KPA = (10.0, 25.0, 50.0, 100.0)


@dataclass
class TrainConfig:
    """Everything that decides a training run (recorded in the model file).

    What each field means: ``FIELD_HELP`` (also ``softarm_train --help``).
    """

    losses: str = "f+c"
    consistency_weight: float = 1.0
    consistency_updates_forward: bool = False
    rollout: int = 1
    window: int = 3
    hidden: int = 32
    layers: int = 2
    fc: int = 16
    forward_output: str = "sigmoid"
    play_radii_kpa: tuple[float, ...] = PLAY_RADII_KPA
    batch_size: int = 32
    learning_rate: float = 2e-3
    lr_decay: float = 0.5
    lr_patience: int = 2
    epochs: int = 30
    patience: int = 6
    min_delta: float = 1e-4
    stopping: str = "loss"
    grad_clip: float = 1.0
    val_fraction: float = 0.15
    split: str = "auto"
    seed: int = 0
    min_train_windows: int = 64
    min_val_windows: int = 16

    def __post_init__(self) -> None:
        check_config(self)
        if self.losses not in LOSS_SETS:
            raise DatasetError(f"losses must be one of {', '.join(LOSS_SETS)}, not {self.losses}")
        if self.rollout < 1 or self.window < 2:
            raise DatasetError("rollout must be >= 1 and window >= 2")
        if not 0.0 < self.val_fraction < 0.5:
            raise DatasetError(f"val_fraction {self.val_fraction} must be in (0, 0.5)")
        try:
            self.play_radii_kpa = hysteresis.check_radii(self.play_radii_kpa)
        except ConfigError as error:
            raise DatasetError(str(error)) from error


@dataclass
class Trained:
    """The outcome of ``train``: both networks (best epoch), normalization and record."""

    forward: ForwardModel
    inverse: InverseModel
    norm: Normalization
    config: TrainConfig
    arm_config: dict[str, Any]
    metrics: dict[str, Any]
    history: list[dict[str, float]]
    provenance: dict[str, Any] = field(default_factory=dict)
    workspace: dict[str, Any] = field(default_factory=dict)
    #: The campaigns' mean base orientation (``BaseReference.to_meta``), None if not recorded.
    base_orientation: dict[str, Any] | None = None
    #: The span of the training commands (``PressureSpan.to_dict``), where F is known.
    pressure_span: dict[str, Any] | None = None


def build_networks(config: TrainConfig) -> tuple[ForwardModel, InverseModel]:
    """F and G with the configured shapes (fresh weights from torch's current seed)."""
    shape = {"window": config.window, "hidden": config.hidden, "layers": config.layers}
    forward = ForwardModel(
        **shape,
        fc=config.fc,
        output=config.forward_output,
        play_radii_kpa=config.play_radii_kpa,
    )
    inverse = InverseModel(**shape, fc=config.fc)
    return forward, inverse


def _to_batch(data: _Tensors, targets: np.ndarray, config: TrainConfig):
    """The windows of ``targets``: pressures, positions, play state after the first row."""
    index = torch.as_tensor(targets[:, None] + np.arange(-config.window, config.rollout))
    play = None if data.play is None else data.play[index[:, 0]]
    return data.u[index], data.p[index], play


@dataclass(frozen=True)
class _Tensors:
    """Every frame in z-space: pressures, positions and (with play radii) the play state."""

    u: torch.Tensor
    p: torch.Tensor
    play: torch.Tensor | None


@torch.no_grad()
def validate(
    forward: ForwardModel,
    inverse: InverseModel,
    *,
    data: _Tensors,
    targets: np.ndarray,
    config: TrainConfig,
    norm: Normalization,
) -> dict[str, float]:
    """Validation losses (z-space) and errors in physical units over ``targets``."""
    forward.eval()
    inverse.eval()
    u, p, play = _to_batch(data, targets, config)
    terms = loss_terms(config.losses, forward, inverse, u, p, history=config.window, play=play)
    h = config.window
    p_scale = torch.as_tensor(norm.p_std_m, dtype=p.dtype) * 1000.0
    u_scale = torch.as_tensor(norm.u_std_kpa, dtype=u.dtype)
    forward_mm = torch.linalg.norm((forward(u[:, : h + 1], play) - p[:, h]) * p_scale, dim=-1)
    pressures, positions = rollout(forward, inverse, u, p, h, play=play)
    consistency_mm = torch.linalg.norm((positions[:, 0] - p[:, h]) * p_scale, dim=-1)
    inverse_kpa = torch.sqrt(torch.mean(((pressures[:, 0] - u[:, h]) * u_scale) ** 2))
    return {
        "loss": float(terms.total(config.consistency_weight)),
        "forward": float(terms.forward),
        "inverse": float(terms.inverse) if terms.inverse is not None else float("nan"),
        "consistency": float(terms.consistency) if terms.consistency is not None else float("nan"),
        "forward_mean_mm": float(forward_mm.mean()),
        "consistency_mean_mm": float(consistency_mm.mean()),
        "inverse_rmse_kpa": float(inverse_kpa),
    }


def stopping_value(validation: Mapping[str, float], stopping: str) -> float:
    """The validation figure the stopping rule ``stopping`` minimises (lower is better).

    ``loss``: the loss set's own validation loss, so f+i, f+i+c and f+c are selected by
    different numbers. ``common``: mean F error plus mean F(G) error in mm, one number
    every loss set is selected by.
    """
    if stopping not in STOPPING_RULES:
        raise DatasetError(f"stopping {stopping!r}: must be one of {', '.join(STOPPING_RULES)}")
    if stopping == "common":
        return validation["forward_mean_mm"] + validation["consistency_mean_mm"]
    return validation["loss"]


def select_epoch(history: Sequence[Mapping[str, float]], stopping: str, min_delta: float) -> int:
    """The epoch (1-based) training keeps under the rule ``stopping``.

    The last epoch whose stopping figure beat the best before it by more than
    ``min_delta`` (relative); 0 if no figure was finite.
    """
    best_value, best_epoch = float("inf"), 0
    for row in history:
        value = stopping_value(row, stopping)
        if value < best_value * (1.0 - min_delta):
            best_value, best_epoch = value, int(row["epoch"])
    return best_epoch


def train(
    datasets: Sequence[Dataset],
    names: Sequence[str],
    config: TrainConfig,
    arm_config: Mapping[str, Any],
    log: Callable[[str], None] = print,
) -> Trained:
    """Train F and G on ``datasets`` (all recorded on ``arm_config``'s arm)."""
    started = time.monotonic()
    torch.manual_seed(config.seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng(config.seed)

    # Data: check, split into contiguous train/validation blocks, cut windows.
    frames: Frames = frames_from_datasets(
        datasets,
        names,
        arm=arm_config,
        val_fraction=config.val_fraction,
        split=config.split,
    )
    train_t = window_targets(frames, config.window, config.rollout, train=True)
    val_t = window_targets(frames, config.window, config.rollout, train=False)
    if len(train_t) < config.min_train_windows or len(val_t) < config.min_val_windows:
        raise DatasetError(
            f"too few frames: {len(frames.usable)} frames ({int(frames.usable.sum())} valid) "
            f"give {len(train_t)} training and {len(val_t)} validation windows of "
            f"{config.window + config.rollout} consecutive valid frames; need at least "
            f"{config.min_train_windows} and {config.min_val_windows}"
        )
    fit_rows = frames.usable & frames.train
    norm = Normalization.fit(frames.u_kpa[fit_rows], frames.p_m[fit_rows])
    u_np, p_np = norm.u_to_z(frames.u_kpa), norm.p_to_z(frames.p_m)
    radii = np.asarray(config.play_radii_kpa, dtype=float)
    play = None
    if len(radii):
        # The operators run on the commands as the arm got them, episode by episode.
        states = hysteresis.states(frames.u_kpa, frames.episode_start, radii)
        play = torch.as_tensor(norm.play_to_z(states), dtype=torch.float32)
    data = _Tensors(
        torch.as_tensor(u_np, dtype=torch.float32),
        torch.as_tensor(p_np, dtype=torch.float32),
        play,
    )
    log(
        f"{len(frames.usable)} frames, {len(train_t)} training / {len(val_t)} validation "
        f"windows ({frames.split}); losses {config.losses}"
    )

    # Networks, with the z-space statistics of the training windows as buffers.
    forward, inverse = build_networks(config)
    stats = z_statistics(
        u_np,
        p_np,
        train_t,
        history=config.window,
        max_pressure_kpa=description_of(arm_config).max_pressure_kpa,
        norm=norm,
        play_radii_kpa=radii,
    )
    set_statistics(forward, inverse, stats)
    parameters = [*forward.parameters(), *inverse.parameters()]
    optimizer = torch.optim.Adam(parameters, lr=config.learning_rate)
    plateau = None
    if config.lr_decay < 1.0:
        # "Better" as in select_epoch: below the best figure by min_delta, relative.
        plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer,
            factor=config.lr_decay,
            patience=config.lr_patience,
            threshold=config.min_delta,
            eps=0.0,
        )

    initial = validate(forward, inverse, data=data, targets=val_t, config=config, norm=norm)
    history: list[dict[str, float]] = []
    best_epoch, best_state = 0, None
    for epoch in range(1, config.epochs + 1):
        forward.train()
        inverse.train()
        order = rng.permutation(train_t)
        running = 0.0
        rate = optimizer.param_groups[0]["lr"]
        for start in range(0, len(order), config.batch_size):
            u, p, play = _to_batch(data, order[start : start + config.batch_size], config)
            terms = loss_terms(
                config.losses,
                forward,
                inverse,
                u,
                p,
                history=config.window,
                play=play,
                consistency_updates_forward=config.consistency_updates_forward,
            )
            loss = terms.total(config.consistency_weight)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(parameters, config.grad_clip)
            optimizer.step()
            running += float(loss.detach()) * len(u)
        val = validate(forward, inverse, data=data, targets=val_t, config=config, norm=norm)
        history.append(
            {"epoch": epoch, "learning_rate": rate, "train_loss": running / len(order), **val}
        )
        improved = select_epoch(history, config.stopping, config.min_delta) == epoch
        if plateau is not None:
            plateau.step(stopping_value(history[-1], config.stopping))
        if improved:
            best_epoch = epoch
            best_state = (copy.deepcopy(forward.state_dict()), copy.deepcopy(inverse.state_dict()))
        log(
            f"epoch {epoch:3d}  train {running / len(order):.4f}  val {val['loss']:.4f}  "
            f"F {val['forward_mean_mm']:.1f} mm  F(G) {val['consistency_mean_mm']:.1f} mm  "
            f"G {val['inverse_rmse_kpa']:.1f} kPa  lr {rate:.1e}{'  *' if improved else ''}"
        )
        if epoch - best_epoch >= config.patience:
            log(
                f"early stop: no better validation {config.stopping} figure for "
                f"{config.patience} epochs"
            )
            break

    # Keep the best epoch.
    if best_state is None:
        raise DatasetError(
            f"training diverged: the validation {config.stopping} figure was never finite"
        )
    forward.load_state_dict(best_state[0])
    inverse.load_state_dict(best_state[1])
    metrics = {
        "best_epoch": best_epoch,
        "epochs_run": len(history),
        "train_seconds": time.monotonic() - started,
        "validation": history[best_epoch - 1],
        "initial_validation": initial,
        "train_windows": len(train_t),
        "val_windows": len(val_t),
    }
    provenance = {
        "inputs": list(names),
        "datasets": [dict(d.provenance) for d in datasets],
        "frames": len(frames.usable),
        "valid_frames": int(frames.usable.sum()),
        "split": frames.split,
    }
    workspace = Workspace.from_positions(frames.p_m[fit_rows]).to_dict()
    noise = max((n for d in datasets if (n := d.campaign_noise_kpa) is not None), default=None)
    spread = min_spread_kpa(noise)
    span = PressureSpan.fit(frames.u_kpa[fit_rows], spread)
    noise_note = (
        "no dataset records its campaign's noise" if noise is None else f"noise {noise:g} kPa"
    )
    log(
        f"the training commands span {span.dimensions} of {span.mean_kpa.size} pressure "
        f"directions (a spread of at least {spread:g} kPa; {noise_note})"
    )
    references = [d.base_reference for d in datasets if d.base_reference is not None]
    base_orientation = None
    if references:
        base_orientation = BaseReference.combine(references).to_meta()
        log(
            f"posture reference: base tilt {base_orientation['tilt_deg']} deg, mean of "
            f"{base_orientation['samples']} samples"
        )
    else:
        log(
            "WARNING: no dataset records the base orientation (bodies/arm_base): the "
            "controller will judge the posture against the start of each run"
        )
    return Trained(
        forward,
        inverse,
        norm,
        config,
        dict(arm_config),
        metrics,
        history,
        provenance,
        workspace,
        base_orientation,
        span.to_dict(),
    )


def to_arrays_meta(trained: Trained) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The model file's content: arrays (weights, buffers) and the meta document."""
    arrays = {
        **state_arrays(trained.forward, "forward"),
        **state_arrays(trained.inverse, "inverse"),
    }
    meta = {
        "networks": {
            "window": trained.config.window,
            "hidden": trained.config.hidden,
            "layers": trained.config.layers,
            "fc": trained.config.fc,
            "forward_output": trained.config.forward_output,
            "play_radii_kpa": list(trained.config.play_radii_kpa),
        },
        "normalization": normalization_to_meta(trained.norm),
        "training": asdict(trained.config),
        "arm_config": trained.arm_config,
        "fingerprint": trained.arm_config["fingerprint"],
        "metrics": trained.metrics,
        "history": trained.history,
        "provenance": trained.provenance,
        "workspace": trained.workspace,
        "base_orientation": trained.base_orientation,
        "pressure_span": trained.pressure_span,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "torch_version": torch.__version__,
    }
    return arrays, meta


def save(trained: Trained, path: str | Path) -> Path:
    """Write the one model file (weights, normalization, config, arm, metrics, sources)."""
    return write_model_file(path, *to_arrays_meta(trained))


def load_networks(path: str | Path) -> tuple[ForwardModel, InverseModel, dict[str, Any]]:
    """F and G (torch, float32) from a model file, and its meta document."""
    arrays, meta = read_model_file(path)
    shape = meta["networks"]
    config = TrainConfig(
        window=shape["window"],
        hidden=shape["hidden"],
        layers=shape["layers"],
        fc=shape["fc"],
        forward_output=shape["forward_output"],
        play_radii_kpa=tuple(shape.get("play_radii_kpa", ())),
    )
    forward, inverse = build_networks(config)
    load_state_arrays(forward, arrays, "forward")
    load_state_arrays(inverse, arrays, "inverse")
    meta["normalization_object"] = normalization_from_meta(meta)
    return forward.eval(), inverse.eval(), meta


def plot_history(history: Sequence[Mapping[str, float]], path: str | Path, title: str) -> Path:
    """PNG of the training curves: losses (log scale) and validation errors."""
    import matplotlib  # noqa: PLC0415 (plotting only here; keeps imports light)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    epochs = [h["epoch"] for h in history]
    figure, (losses, errors) = plt.subplots(1, 2, figsize=(11, 4))
    losses.plot(epochs, [h["train_loss"] for h in history], label="train L")
    for key in ("loss", "forward", "inverse", "consistency"):
        values = [h[key] for h in history]
        if np.isfinite(values).any():
            losses.plot(epochs, values, label=f"val {key}")
    losses.set_yscale("log")
    losses.set_xlabel("epoch")
    losses.set_ylabel("loss (z-space MSE)")
    losses.legend()
    errors.plot(epochs, [h["forward_mean_mm"] for h in history], label="F mean error (mm)")
    errors.plot(epochs, [h["consistency_mean_mm"] for h in history], label="F(G) - target (mm)")
    errors.set_xlabel("epoch")
    errors.set_ylabel("validation error, mm")
    errors.legend()
    figure.suptitle(title)
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def load_inputs(
    paths: Sequence[str | Path], arm: Mapping[str, Any] | None = None
) -> tuple[list[Dataset], list[str]]:
    """Datasets from ``.npz`` files and bag directories (each bag directory is one input).

    Each input's arm is the one it records; ``arm`` (a record), if given, is checked
    against every input.
    """
    datasets, names = [], []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            datasets.append(dataset_io.from_bags([path]))
        elif path.is_file():
            datasets.append(Dataset.load(path))
        else:
            raise DatasetError(f"{path}: no such dataset file or bag directory")
        names.append(str(path))
        if arm is not None:
            check_same_arm(
                arm,
                datasets[-1].arm_config,
                f"{path} records arm {{actual}}, but --arm names {{expected}}",
                error=DatasetError,
            )
    return datasets, names


#: What each TrainConfig field means (``softarm_train --help`` shows it).
FIELD_HELP: dict[str, str] = {
    "losses": "loss set: f+i, f+i+c or f+c (the paper's Table I)",
    "consistency_weight": "lambda in L = L_forward + lambda * L_consistency",
    "consistency_updates_forward": "let L_consistency train F too (F's weights detached if not)",
    "rollout": "target steps per window (> 1: multi-step consistency rollout)",
    "window": "steps F sees: the past steps and the target step",
    "hidden": "LSTM width of F and G",
    "layers": "LSTM layers of F and G",
    "fc": "width of the fully connected layer after the LSTM",
    "forward_output": "F's output layer: sigmoid (bounded to the training tips' box, "
    "widened) or linear",
    "play_radii_kpa": "radii of the play operators whose lags F sees at each step, kPa "
    "(none: the paper's F; a deviation from the paper)",
    "batch_size": "training windows per batch",
    "learning_rate": "Adam's learning rate",
    "lr_decay": "factor on the learning rate once more than lr_patience epochs in a row "
    "brought no better stopping figure (1: a constant rate; a deviation from the paper)",
    "lr_patience": "epochs in a row without a better stopping figure that the rate keeps",
    "epochs": "upper bound on epochs; early stopping usually ends sooner",
    "patience": "epochs without a better stopping figure before stopping",
    "min_delta": "improvement that counts, relative to the best stopping figure",
    "stopping": "what selects the epoch: loss (the loss set's own validation loss) or "
    "common (F mm + F(G) mm on validation, the same figure for every loss set)",
    "grad_clip": "gradient norm clipped to this (a deviation from the paper)",
    "val_fraction": "share of the frames held out for validation",
    "split": "validation split: auto (by episode with >= 3 episodes, else by time), "
    "episode or time",
    "seed": "seed of the weights' initialisation and the batches' order",
    "min_train_windows": "fewer training windows than this is an error",
    "min_val_windows": "fewer validation windows than this is an error",
}


def add_config_arguments(parser: argparse.ArgumentParser, exclude: Iterable[str] = ()) -> None:
    """The one definition of the training options: one per TrainConfig field.

    ``softarm_train`` takes them all; ``softarm_ablation`` all but those it sets
    itself (``exclude``: the loss set and the seed).
    """
    for name, value in asdict(TrainConfig()).items():
        if name in exclude:
            continue
        flag = "--" + name.replace("_", "-")
        text = f"{FIELD_HELP[name]} (default: %(default)s)"
        if isinstance(value, bool):
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=value, help=text
            )
        elif isinstance(value, tuple):
            parser.add_argument(
                flag, type=float, nargs="*", default=value, metavar="KPA", help=text
            )
        else:
            parser.add_argument(
                flag, type=type(value), default=value, metavar=name.upper(), help=text
            )


def config_options(args: argparse.Namespace) -> dict[str, Any]:
    """The TrainConfig fields that ``add_config_arguments`` gave ``args``, by name."""
    return {name: getattr(args, name) for name in asdict(TrainConfig()) if hasattr(args, name)}


def config_from_arguments(args: argparse.Namespace, **override: Any) -> TrainConfig:
    """A TrainConfig from parsed arguments (with ``override`` applied)."""
    return TrainConfig(**{**config_options(args), **override})


@command_main("softarm_train")
def main(argv: Sequence[str] | None = None) -> int:
    """``softarm_train``: train F and G on datasets or bags, write the model file."""
    parser = argparse.ArgumentParser(prog="softarm_train", description=__doc__.split("\n")[0])
    parser.add_argument("inputs", nargs="+", help="dataset .npz files or bag directories")
    parser.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    parser.add_argument(
        "--arm",
        default=None,
        help="arm description (or record .json) to check the inputs' recorded arm against",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--quiet", action="store_true", help="no per-epoch progress")
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    inputs = [*args.inputs, *([args.arm] if args.arm else [])]
    check_output(args.output, inputs, "output")
    check_output(Path(args.output).with_suffix(".png"), inputs, "the plot beside the output")
    torch.set_num_threads(check_threads(args.threads))
    config = config_from_arguments(args)
    datasets, names = load_inputs(args.inputs, load_arm(args.arm) if args.arm else None)
    trained = train(
        datasets,
        names,
        config,
        datasets[0].arm_config,
        log=(lambda _: None) if args.quiet else print,
    )
    path = save(trained, args.output)
    png = plot_history(trained.history, path.with_suffix(".png"), f"{path.name}: {config.losses}")
    val = trained.metrics["validation"]
    print(
        f"wrote {path} and {png}: best epoch {trained.metrics['best_epoch']}, validation "
        f"F {val['forward_mean_mm']:.1f} mm, F(G) {val['consistency_mean_mm']:.1f} mm, "
        f"{trained.metrics['train_seconds']:.0f} s"
    )
    return 0
