"""`uavjam` subcommands: each module has `register(parser)`, which sets `func(args) -> exit code`."""
