"""``python -m sonarcal`` runs the command-line interface."""

from .cli import main

if __name__ == "__main__":  # worker processes (extract --jobs) import this module too
    main()
