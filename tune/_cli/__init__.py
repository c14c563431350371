"""The `diffsim tune` and `diffsim passivity` subcommands (found through the
`diffsim.commands` entry-point group)."""
