"""One module per ``augv`` subcommand; each defines ``register(subparsers)``."""
