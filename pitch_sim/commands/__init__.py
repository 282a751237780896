"""Subcommands of the pitch-sim CLI, one module each."""
