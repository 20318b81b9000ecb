"""``python -m sonarcal`` runs the command-line interface."""

from .cli import main

main()
