"""Skill-library tests.  The suite runs with ``--import-mode=importlib``, so this folder is put on
``sys.path`` for the shared helper module ``parse_corpus`` (the parse corpus and its checker)."""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
