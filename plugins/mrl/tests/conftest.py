"""Lets the tests import their small pass generator (``mrl_synth``) under ``--import-mode=importlib``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
