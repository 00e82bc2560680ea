"""One module per `rig` subcommand; each exposes HELP, add_arguments(parser) and run(args) -> int."""
