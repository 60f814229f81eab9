"""Layer 4, the process and the command line: the ``augv`` entry point and its subcommands,
benchmarks and pictures."""
