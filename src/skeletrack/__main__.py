"""``python -m skeletrack`` runs the command line."""

from .cli import run

run()
