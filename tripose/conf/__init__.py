"""The Hydra configs (a package so that Hydra finds them in an installed tripose)."""
from pathlib import Path

#: The config folder, shipped inside the package (found the same way in a checkout and a wheel).
CONF_DIR = Path(__file__).resolve().parent
