"""One module per ``bevfg`` subcommand; the registry is :data:`bevfg.cli.COMMANDS`."""
