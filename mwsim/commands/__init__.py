"""Subcommands of the mwsim CLI: one module per user task (see mwsim.cli)."""
