"""Subcommands of the `aligner` CLI, one module each."""
