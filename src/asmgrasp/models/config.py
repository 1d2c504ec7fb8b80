"""Training settings (light to import: the command line builds its options from them)."""

from __future__ import annotations

from dataclasses import dataclass

from asmgrasp.config import is_integer_in, setting
from asmgrasp.errors import SettingError


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; the defaults run on a laptop's CPU."""

    epochs: int = setting(30, "epochs at most")
    batch: int = setting(128, "examples per batch")
    lr: float = setting(1e-3, "Adam's learning rate")
    weight_decay: float = 1e-5
    patience: int = setting(6, "epochs without a better validation loss before stopping")
    stage_patience: int = 2  # curriculum: epochs without progress before the next stage
    seed: int = setting(0, "the seed of the initial weights and the batch order")
    mode: str = setting("curriculum", "IQN: curriculum (the paper), direct (the final threshold only) or ordinal (all at once)")
    uncertainty: bool = setting(
        True, "GDN: also predict a variance per component (Gaussian NLL; --no-uncertainty: the paper's MSE); IQN reads it"
    )
    context: bool = True  # the networks also read the whole part's context (features.part_context)
    symmetry: bool = True  # each training example reflected at random (features.mirror: exact symmetries as free data)
    lr_decay: float = 0.5  # the learning rate times this after ``lr_patience`` epochs without a better validation loss
    lr_patience: int = 2

    def __post_init__(self) -> None:
        for key, lo in (("epochs", 1), ("batch", 1), ("patience", 1), ("stage_patience", 1), ("lr_patience", 1)):
            value = getattr(self, key)
            if not is_integer_in(value, lo):
                raise SettingError("TrainConfig", key, f"must be an integer >= {lo}, got {value!r}")
        if not (isinstance(self.lr, float) and 0 < self.lr < 1):
            raise SettingError("TrainConfig", "lr", f"must be in (0, 1), got {self.lr!r}")
        if not (isinstance(self.lr_decay, float) and 0 < self.lr_decay <= 1):
            raise SettingError("TrainConfig", "lr_decay", f"must be in (0, 1], got {self.lr_decay!r}")
        if self.mode not in ("curriculum", "direct", "ordinal"):
            raise SettingError("TrainConfig", "mode", f"must be curriculum, direct or ordinal, got {self.mode!r}")
