"""Where a vehicle's gain files live: ``configs/gains/<vehicle>/`` (configs/README.md).

``<vehicle>`` is a ``configs/vehicles/<vehicle>.toml``; in its folder

* ``<controller>.toml``: the gains the vehicle's profiles fly, written by the fair
  tuning on the setpoint path (``benchmarks/tune_campaign.py``) with its provenance;
* ``<controller>-default.toml``: the hand defaults that tuning starts from;
* ``<controller>-study.toml``: the in-process six-channel study's tuning
  (``benchmarks/tune_controllers.py``), what the study flies on that vehicle;
* any other ``<controller>-<variant>.toml``: a variant its name describes (ablations,
  the paper's printed gains).
"""

from __future__ import annotations

from pathlib import Path

GAINS_DIR = Path(__file__).resolve().parents[2] / "configs" / "gains"


def vehicle_gains_dir(vehicle: str, root: Path | None = None) -> Path:
    return (root or GAINS_DIR) / vehicle


def flown_gains_path(controller: str, directory: Path) -> Path:
    """The tuned gains in a vehicle's folder: what its profiles fly."""
    return Path(directory) / f"{controller}.toml"


def default_gains_path(controller: str, directory: Path) -> Path:
    return Path(directory) / f"{controller}-default.toml"


def study_gains_path(controller: str, vehicle: str, root: Path | None = None) -> Path:
    return vehicle_gains_dir(vehicle, root) / f"{controller}-study.toml"
