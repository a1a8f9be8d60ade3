"""The C firmware's source tree as package data (`ddtrack.c_export`): the C build finds it here in any install."""
from pathlib import Path

ROOT = Path(__file__).resolve().parent
