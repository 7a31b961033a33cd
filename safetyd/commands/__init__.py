"""One module per ``safetyd`` subcommand: ``add_parser(sub)`` and ``run(args)``."""
