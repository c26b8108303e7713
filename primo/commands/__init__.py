"""Subcommands of the ``primo`` CLI, one module per area; each has ``register(subparsers)``."""
