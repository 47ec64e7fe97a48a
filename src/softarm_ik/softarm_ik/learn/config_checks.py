"""Checks of ``softarm_train``'s options, each failure one line naming the option.

``check_config`` runs whenever a ``TrainConfig`` is made (so ``softarm_ablation`` gets
it too): every count is a whole number of at least one, every rate, weight and
tolerance a finite number in its range. No torch here.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from softarm_ik.data.checks import DatasetError

#: Options that count something: at least 1.
_COUNTS = (
    "rollout",
    "hidden",
    "layers",
    "fc",
    "batch_size",
    "epochs",
    "patience",
    "lr_patience",
    "min_train_windows",
    "min_val_windows",
)
#: Options that must be finite and above 0.
_POSITIVE = ("learning_rate", "grad_clip")
#: Options that must be finite and 0 or more.
_NON_NEGATIVE = ("consistency_weight", "min_delta")
_OUTPUTS = ("sigmoid", "linear")
#: Early-stopping rules (``softarm_ik.learn.train.stopping_value``): the loss set's own
#: validation loss, or one figure for every loss set (F mm + F(G) mm on validation).
STOPPING_RULES = ("loss", "common")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_config(config: Any) -> None:
    """Raise ``DatasetError`` naming the option unless every field of ``config`` is usable."""
    values = asdict(config)
    for name in _COUNTS:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise DatasetError(f"{_flag(name)} {value!r}: must be a whole number of 1 or more")
    for name in _POSITIVE + _NON_NEGATIVE:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DatasetError(f"{_flag(name)} {value!r}: must be a number")
        low_ok = value > 0 if name in _POSITIVE else value >= 0
        if not math.isfinite(value) or not low_ok:
            bound = "above 0" if name in _POSITIVE else "0 or more"
            raise DatasetError(f"{_flag(name)} {value!r}: must be a finite number {bound}")
    if values["forward_output"] not in _OUTPUTS:
        raise DatasetError(
            f"--forward-output {values['forward_output']!r}: must be one of {', '.join(_OUTPUTS)}"
        )
    if values["stopping"] not in STOPPING_RULES:
        raise DatasetError(
            f"--stopping {values['stopping']!r}: must be one of {', '.join(STOPPING_RULES)}"
        )
    decay = values["lr_decay"]
    if not (isinstance(decay, int | float) and math.isfinite(decay) and 0.0 < decay <= 1.0):
        raise DatasetError(f"--lr-decay {decay!r}: must lie in (0, 1] (1: a constant rate)")
    val = values["val_fraction"]
    if not (isinstance(val, int | float) and math.isfinite(val) and 0.0 < val < 0.5):
        raise DatasetError(f"--val-fraction {val!r}: must lie in (0, 0.5)")


def check_threads(threads: int) -> int:
    """Return ``threads`` if it is a usable torch thread count."""
    if threads < 1:
        raise DatasetError(f"--threads {threads}: must be 1 or more")
    return threads
