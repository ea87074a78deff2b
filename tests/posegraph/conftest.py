"""The pose-graph tests share posegraph_helpers.py (the tests run with --import-mode=importlib,
which puts no test folder on sys.path)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
