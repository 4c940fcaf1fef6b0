"""annieway-gym: the AnnieWAY behaviour planner's world model, contracts and kernel.

Importing the package registers the gymnasium environments (string entry points only, so no
simulator is imported here).
"""

from pathlib import Path

__version__ = "0.1.0"

DATA_DIR = Path(__file__).resolve().parent / "data"
DARPA_DIR = DATA_DIR / "darpa"

from annieway_gym.registration import register_envs  # noqa: E402

register_envs()
