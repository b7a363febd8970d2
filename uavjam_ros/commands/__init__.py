"""`uavjam` subcommands.

Each module has `register(parser)`, which sets `func(args) -> exit code`.
"""
